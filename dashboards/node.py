"""``streampi node dashboard``: the viser dashboard as a Zenoh node.

Thin wiring: Zenoh subscriptions (through ``nodes.node.Node``, which validates every payload and
counts the bad ones) feed a ``DashboardModel``; a ``DashboardUI`` refresh loop draws it; the page's
buttons publish e-stop / instruction / cache reset and query the simulator's reset. Serves
http://127.0.0.1:8080 by default (loopback only unless ``--host`` says otherwise).
"""
from __future__ import annotations

import argparse
import threading
from typing import Callable

import numpy as np

from dashboards.model import DashboardConfig, DashboardModel, TipFn
from dashboards.ui import ArmsScene, Controls, DashboardUI
from nodes import messages as M
from nodes.node import Manifest, Node, Port, add_args, now, setup_logging
from streampi.types import ARMS, arm_slice

MANIFEST = Manifest(
    node="dashboard",
    doc="viser dashboard: cameras, cached frames, action chunks, health, e-stop",
    reads=(
        Port("image", "the three camera streams (and the cache thumbnails, matched by timestamp)"),
        Port("arm_state", "measured joints of both arms (3D scene, executed path)"),
        Port("chunk", "action chunks: gripper-tip trajectories, inference time, chunk age"),
        Port("cache_status", "frames in the policy's KV cache"),
        Port("executor_status", "e-stop state, loop rate, tracking error"),
        Port("status", "heartbeats and counters of every node"),
        Port("instruction", "the instruction currently sent to the policy"),
        Port("episode", "simulator episode results"),
    ),
    writes=(
        Port("estop", "operator e-stop (latched) and its release"),
        Port("instruction", "instruction typed in the page"),
        Port("cache_reset", "flush the policy's KV cache"),
    ),
    queries=(Port("sim_reset", "reset the simulator to a task + seed"),),
)


def gripper_tip_fn() -> TipFn:
    """(N, 14) joint vectors -> (N, 2, 3) world positions of both gripper tips (robot.kinematics)."""
    from robot.kinematics import ArmKinematics
    from robot.piper import rig

    kin = ArmKinematics()
    mounts = rig.mounts()
    lock = threading.Lock()  # one Pinocchio data buffer, called from several Zenoh threads

    def tips(q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64).reshape(-1, 14)
        out = np.empty((len(q), len(ARMS), 3), dtype=np.float32)
        with lock:
            for n, row in enumerate(q):
                for i, arm in enumerate(ARMS):
                    out[n, i] = (mounts[arm] @ kin.fk(row[arm_slice(arm)][:6], "tip"))[:3, 3]
        return out

    return tips


def load_arms_scene(server) -> ArmsScene:
    """Both arms from the URDF generated in robot/piper, at the rig's mounts."""
    import io

    import yourdfpy

    from robot.piper import rig, urdf

    model = yourdfpy.URDF.load(io.StringIO(urdf.urdf()))
    return ArmsScene(server, model, rig.mounts())


def status_dict(msg: M.Status) -> dict:
    """One flat view of a status message: info, then counters, the state string and its stamp."""
    return {**msg.info, **msg.counters, "state": msg.state, "stamp": msg.timestamp}


class Dashboard:
    """The dashboard wired to a ``Node``: subscriptions in, controls out, viser in between."""

    def __init__(self, node: Node, host: str = "127.0.0.1", port: int = 8080, sim_controls: bool = True,
                 config: DashboardConfig = DashboardConfig(), with_kinematics: bool = True,
                 clock: Callable[[], float] = now) -> None:
        import viser

        self.node = node
        self.clock = clock
        self.model = DashboardModel(config, tip_fn=gripper_tip_fn() if with_kinematics else None)
        self._estop_pub = node.publisher("estop", reliable=True)
        self._instr_pub = node.publisher("instruction", reliable=True)
        self._reset_pub = node.publisher("cache_reset", reliable=True)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        tasks: tuple[str, ...] = ()
        if sim_controls:
            try:
                import sim

                tasks = tuple(getattr(sim, "TASKS", ()))
            except Exception:  # the simulator package is optional on a real-robot PC
                tasks = ()
        controls = Controls(
            estop=self._estop,
            set_instruction=self._set_instruction,
            reset_cache=self._reset_cache,
            sim_reset=self._sim_reset if sim_controls else None,
        )
        arms = load_arms_scene(self.server) if with_kinematics else None
        self.ui = DashboardUI(self.server, self.model, controls, robot=node.keys.robot, tasks=tasks, arms=arms,
                              clock=clock)
        self._subscribe()
        node.info = self._info

    # -- inputs
    def _subscribe(self) -> None:
        n, m, c = self.node, self.model, self.clock
        n.subscribe("image", lambda msg: m.on_image(msg.camera, msg.to_array(), msg.timestamp, c()))
        n.subscribe("arm_state", lambda msg: m.on_joint_state(msg.arm, msg.position, msg.timestamp, c()))
        n.subscribe("chunk", lambda msg: m.on_chunk(msg.actions, msg.timestamp, msg.dt, c(), msg.timings, msg.source))
        n.subscribe("cache_status", lambda msg: m.on_cache_status(
            {"policy": msg.policy, "frames": msg.frames, "capacity": msg.capacity,
             "entries": [{"seq": e.seq, "timestamp": e.timestamp} for e in msg.entries], **msg.extra}, c()))
        n.subscribe("executor_status", lambda msg: m.on_executor_status(status_dict(msg), c()))
        n.subscribe("status", lambda msg: m.on_node_status(msg.node, status_dict(msg), c()))
        n.subscribe("instruction", lambda msg: m.on_instruction(msg.text))
        n.subscribe("episode", lambda msg: m.on_episode(
            {"task": msg.task, "seed": msg.seed, "success": msg.success, "steps": msg.steps, "reason": msg.reason}))
        n.watch_alive(lambda name, alive: m.on_alive(name, alive, c()))

    def _info(self) -> dict:
        return {"url": f"http://{self.server.get_host()}:{self.server.get_port()}",
                "clients": len(self.server.get_clients()), "drawn": dict(self.ui.drawn)}

    # -- controls (called from viser's callback threads)
    def _estop(self, engaged: bool) -> str:
        self._estop_pub.put(M.EStop(engaged, self.clock(), source="dashboard",
                                    reason="operator pressed E-STOP" if engaged else "operator released"))
        return "**E-stop sent** — waiting for the executor to latch." if engaged else "Release sent."

    def _set_instruction(self, text: str) -> str:
        text = text.strip()
        if not text:
            return "Type an instruction first."
        if len(text) > 1024:
            return "Instruction too long (max 1024 characters)."
        self._instr_pub.put(M.Instruction(text, self.clock()))
        return f"Instruction sent: *{text}*"

    def _reset_cache(self) -> str:
        self._reset_pub.put(M.CacheReset(self.clock(), "dashboard"))
        return "Cache reset sent."

    def _sim_reset(self, task: str, seed: int) -> str:
        replies = self.node.query("sim_reset", M.SimReset(task if task != "default" else "", int(seed)), timeout=10.0)
        if not replies:
            return "**Sim reset:** no reply (is the sim node running?)"
        r = replies[0]
        if not isinstance(r, M.SimResetReply) or not r.ok:
            return f"**Sim reset failed:** {getattr(r, 'error', r)}"
        return f"Sim reset: `{r.task}` seed {r.seed} — *{r.instruction}*"

    # -- loop
    def run(self, hz: float = 30.0) -> None:
        """Refresh the page until the node is stopped."""
        stop = self.node.stop_event

        def own_counters() -> None:  # what this node itself dropped, shown on the page
            while not stop.wait(0.5):
                self.model.set_malformed(dict(self.node.rejects.counts))

        t = threading.Thread(target=own_counters, name="dashboard-counters", daemon=True)
        t.start()
        self.node.state = "ok"
        self.ui.run(stop, hz)
        t.join(timeout=1.0)

    def close(self) -> None:
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    p = add_args(argparse.ArgumentParser(prog="streampi node dashboard", description=__doc__.splitlines()[0]))
    p.add_argument("--host", default="127.0.0.1", help="address to serve the page on (default: loopback only)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--hz", type=float, default=30.0, help="least page refresh rate (it also wakes on every frame)")
    p.add_argument("--sim-controls", action=argparse.BooleanOptionalAction, default=None,
                   help="show the simulator task/seed reset (default: when --robot starts with 'sim')")
    p.add_argument("--no-kinematics", action="store_true", help="no 3D arms / trajectories (no Pinocchio)")
    args = p.parse_args(argv)
    setup_logging(args.log_level, "dashboard")
    sim_controls = args.sim_controls if args.sim_controls is not None else args.robot.startswith("sim")
    node = Node.from_args(MANIFEST, args)
    node.install_signal_handlers()
    dash = None
    try:
        dash = Dashboard(node, args.host, args.port, sim_controls=sim_controls, with_kinematics=not args.no_kinematics)
        node.log.info("dashboard on http://%s:%d (robot %s)", args.host, args.port, args.robot)
        dash.run(args.hz)
    finally:
        if dash is not None:
            dash.close()
        node.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
