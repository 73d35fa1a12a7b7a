"""The sim node's --hold-until-turn, in one process over a real Zenoh router: the hold key follows the task's
``robot_turn()`` (the shell game: held from the reset until the game master lets go), and a new episode holds again."""

from nodes import sim as sim_node
from nodes.node import Node
from nodes.probe import Probe, wait_for

ROBOT = "simtest"


def test_the_hold_key_follows_the_shell_games_turn_and_comes_back_with_each_episode(router):
    args = sim_node.parse(["--task", "shell_game", "--level", "touch", "--option", "swaps=none", "--image-size", "32",
                           "--hold-until-turn"])
    probe = Probe(ROBOT, router)
    probe.watch("hold")
    node = Node(sim_node.MANIFEST, robot=ROBOT, connect=[router], heartbeat=False)
    try:
        sn = sim_node.SimNode(node, args)
        sn._new_episode("shell_game", 0, "start")  # what run() sends first, the hold included
        assert wait_for(lambda: probe.messages("hold"), 10)
        turns = []  # (sim time, robot's turn) at each frame
        while sn.env.sim.time < 1.5:
            sn.env.sim.advance(1 / 30)
            sn._publish_hold()
            turns.append((float(sn.env.sim.time), sn.env.robot_turn()))
        release = min(t for t, turn in turns if turn)
        assert 0.2 < release < 1.0 and not [t for t, turn in turns if t > release and not turn]
        assert wait_for(lambda: len(probe.messages("hold")) >= 2, 10)
        first, second = probe.messages("hold")[:2]
        assert first.engaged and first.source == "sim" and "not the robot's turn" in first.reason
        assert not second.engaged and sn.held is False  # sent once, at the release frame
        sn._new_episode("shell_game", 1, "reset")
        assert wait_for(lambda: len(probe.messages("hold")) >= 3, 10)
        assert probe.messages("hold")[2].engaged and sn.held
        assert len(probe.messages("hold")) == 3
    finally:
        node.close()
        probe.close()
