"""Arm node: one real PiPER (``robot.piper_real.PiperArm``) bridged to its command/state keys.

    streampi node arm --robot real --arm left --can can0
    streampi node arm --robot real --arm right --can can1

Feedback is published at ``--state-hz`` (nothing while the arm has not reported yet); the newest
command is forwarded to CAN on the same loop (one thread talks to the SDK). The e-stop key
triggers the firmware e-stop at once. Releasing it over the network does NOT re-power the arm
unless ``--remote-resume`` is given: on the PiPER a resume drops power and clears errors, so a
person should be at the arm. On exit the node leaves the motors enabled and holding (disabling
would drop the arm); ``--disable-on-exit`` changes that for supported arms.
"""
from __future__ import annotations

import argparse
import threading

import numpy as np

from nodes import messages as M
from nodes.node import Manifest, Node, Port, Rate, add_args, now, setup_logging
from streampi.types import ARMS

MANIFEST = Manifest(
    node="arm",
    doc="real PiPER driver: arm/<arm>/command -> CAN, CAN feedback -> arm/<arm>/state",
    reads=(
        Port("arm_command", "joint + gripper target for this arm (newest wins, sent on the loop)"),
        Port("estop", "firmware e-stop at once; release re-powers only with --remote-resume"),
    ),
    writes=(Port("arm_state", "measured joints + gripper from CAN feedback, at --state-hz"),),
)
COMMAND_STALE = 0.5  # [s] an older command is not re-sent; the firmware holds the last target


def parse(argv: list[str]) -> argparse.Namespace:
    p = add_args(argparse.ArgumentParser(prog="streampi node arm", description=MANIFEST.doc))
    p.add_argument("--arm", choices=ARMS, required=True)
    p.add_argument("--can", default=None, help="CAN port (default: can0 for left, can1 for right)")
    p.add_argument("--bustype", default="socketcan", help="python-can bus type ('virtual' for tests)")
    p.add_argument("--speed-rate", type=int, default=100, help="PiPER MOVE J speed percentage")
    p.add_argument("--state-hz", type=float, default=200.0)
    p.add_argument("--enable-timeout", type=float, default=5.0)
    p.add_argument("--remote-resume", action="store_true", help="let an e-stop release on the key re-enable the arm")
    p.add_argument("--disable-on-exit", action="store_true")
    return p.parse_args(argv)


class ArmNode:
    def __init__(self, node: Node, arm, args: argparse.Namespace) -> None:
        self.node, self.arm, self.args = node, arm, args
        self.side = args.arm
        self._lock = threading.Lock()
        self._command: tuple[np.ndarray, float] | None = None
        self._estop: bool | None = None
        self.estopped = False
        self.state_pub = node.publisher("arm_state", express=True, arm=self.side)
        node.subscribe("arm_command", self.on_command, arm=self.side)
        node.subscribe("estop", self.on_estop)
        node.info = lambda: {"arm": self.side, "can": args.can, "estop": self.estopped,
                             "sent": getattr(arm, "sent_commands", 0)}

    def on_command(self, msg: M.JointCommand) -> None:
        with self._lock:
            self._command = (msg.position, now())

    def on_estop(self, msg: M.EStop) -> None:
        if msg.engaged:  # at once, from the Zenoh thread: do not wait for the loop
            self.arm.estop()
            self.estopped = True
            self.node.log.warning("e-stop: %s %s", msg.source, msg.reason)
        with self._lock:
            self._estop = msg.engaged

    def step(self, seq: int) -> None:
        with self._lock:
            cmd, self._command = self._command, None
            estop, self._estop = self._estop, None
        if estop is False and self.estopped:
            if self.args.remote_resume:
                self.arm.resume()
                self.estopped = not self.arm.enable(self.args.enable_timeout)
            else:
                self.node.count("resume_refused")
                self.node.log.warning("e-stop released on the key, but this arm stays stopped: restart the node "
                                      "at the arm (or run it with --remote-resume)")
        if cmd is not None and not self.estopped and now() - cmd[1] < COMMAND_STALE:
            self.arm.command(cmd[0])
            self.node.count("commands")
        fb = self.arm.read()
        if not np.all(np.isfinite(fb.position)):
            self.node.count("no_feedback")
            self.node.state = "waiting for CAN feedback"
            return
        self.state_pub.put(M.JointState(self.side, fb.timestamp, fb.position.astype(np.float32), None, seq))
        self.node.state = "estop" if self.estopped or fb.estopped else (fb.error or "ok")

    def run(self) -> None:
        rate, seq = Rate(self.args.state_hz), 0
        while self.node.running:
            self.step(seq)
            seq += 1
            if not rate.wait(self.node.stop_event):
                break


def main(argv: list[str]) -> int:
    args = parse(argv)
    args.can = args.can or ("can0" if args.arm == "left" else "can1")
    setup_logging(args.log_level, args.name or f"arm-{args.arm}")
    from robot.piper_real import PiperArm

    arm = PiperArm(args.can, args.arm, bustype=args.bustype, speed_rate=args.speed_rate).connect()
    node = Node(MANIFEST, robot=args.robot, zenoh_config_path=args.zenoh_config, connect=args.connect,
                listen=args.listen, name=args.name or f"arm-{args.arm}")
    node.install_signal_handlers()
    try:
        if not arm.enable(args.enable_timeout):
            node.log.error("arm %s on %s did not report enabled within %.1f s", args.arm, args.can, args.enable_timeout)
            return 1
        ArmNode(node, arm, args).run()
    finally:
        if args.disable_on_exit:
            arm.disable()
        arm.close()
        node.close()
    return 0
