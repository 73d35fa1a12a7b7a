"""``streampi sim``: --list, --save (a real video), --check."""
import av

from sim import cli
from streampi.cli import main as streampi_main


def test_list(capsys):
    assert streampi_main(["sim", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("shell_game", "rolling_bottle", "cup_sleeve", "pen_bottle"):
        assert name in out
    assert "Pick up the cup that contains the hidden object after the shuffles." in out


def test_save_writes_a_video(tmp_path, capsys):
    path = tmp_path / "episode.mp4"
    assert cli.main(["--task", "shell_game", "--seed", "3", "--save", str(path), "--size", "48"]) == 0
    assert "success" in capsys.readouterr().out
    with av.open(str(path)) as f:
        frames = list(f.decode(video=0))
    assert len(frames) == 135 and frames[0].width == 3 * 48


def test_check_without_writing(capsys):
    assert cli.main(["--task", "rolling_bottle", "--check", "2", "--no-write"]) == 0
    out = capsys.readouterr().out
    assert "| rolling_bottle | lift | expert | 2/2 |" in out and "| hold | 0/2 |" in out
