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


def test_sim_node_task_options_reach_the_task(capsys):
    import pytest

    import sim as simlib
    from nodes import sim as sim_node

    args = sim_node.parse(["--task", "shell_game", "--level", "touch", "--option", "swaps=none"])
    kw = sim_node.task_options(args)
    assert kw == {"level": "touch", "swaps": "none"}
    env = simlib.make("shell_game", seed=0, image_size=32, **kw)
    try:
        assert env.level == "touch" and env.swap_set == ("L", "M", "R")
    finally:
        env.close()
    with pytest.raises(SystemExit):
        sim_node.parse(["--option", "swaps"])
    assert "KEY=VALUE" in capsys.readouterr().err
