"""The viser page: builds the layout once, then ``refresh()`` redraws what changed in the model.

Layout: left panel = what the policy sees and remembers (three cameras, the KV-cache thumbnails);
right panel = safety (e-stop banner and buttons), node health, controls (instruction, cache reset,
sim reset); a panel below it holds the plots; the 3D scene shows both arms, the current and
previous action chunk as gripper-tip trajectories and the path actually executed.

Element ids/classes used by tests and users' scripts: ``#streampi-estop`` (``data-estop`` =
latched | holding | armed | unknown), ``.streampi-cache-thumb`` (one per cache entry, ``data-seq``),
``#streampi-cache`` (``data-count``, ``data-policy``), ``#streampi-nodes``.
"""
from __future__ import annotations

import base64
import html
import threading
import time
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np
import viser
import viser.uplot

from dashboards.model import (
    PLOTS,
    DashboardModel,
    Thumb,
    format_age,
    polyline_segments,
    trajectory_colors,
)
from streampi.types import CAMERAS, arm_slice


@dataclass
class Controls:
    """What the page's buttons do. The node wires these to Zenoh; tests can pass plain functions.

    Each returns a short message shown under the controls (or raises; the error is shown)."""

    estop: Callable[[bool], str]  # True = engage (latched), False = release
    set_instruction: Callable[[str], str]
    reset_cache: Callable[[], str]
    sim_reset: Callable[[str, int], str] | None = None  # (task, seed); None on real robots


class ArmsScene:
    """Both PiPER arms (the generated URDF) in the 3D scene, posed from the measured 14-dim state."""

    def __init__(self, server: viser.ViserServer, urdf, mounts: dict[str, np.ndarray]):
        # urdf: a yourdfpy.URDF; mounts: arm -> (4, 4) world pose of its base (robot/piper/rig.py)
        from viser.extras import ViserUrdf

        self._urdfs = {}
        for arm, t in mounts.items():
            wxyz = viser.transforms.SO3.from_matrix(np.asarray(t)[:3, :3]).wxyz
            server.scene.add_frame(f"/arms/{arm}", position=np.asarray(t)[:3, 3], wxyz=wxyz, show_axes=False)
            self._urdfs[arm] = ViserUrdf(server, urdf, root_node_name=f"/arms/{arm}")
        self._n = {arm: len(u.get_actuated_joint_names()) for arm, u in self._urdfs.items()}
        self._drawn = {arm: np.full(7, np.inf) for arm in mounts}

    def update(self, state: np.ndarray, min_change: float = 1e-3) -> None:
        """Re-pose an arm only when it moved by more than ``min_change`` (rad / m): posing a URDF
        in viser costs ~4 ms per arm, the largest share of the dashboard's CPU."""
        for arm, u in self._urdfs.items():
            q = state[arm_slice(arm)]
            if not np.isfinite(q).all() or np.max(np.abs(q - self._drawn[arm])) < min_change:
                continue
            self._drawn[arm] = q.copy()
            n = self._n[arm]
            # URDF actuated joints: 6 arm joints, then the fingers (each opens half the gripper width)
            cfg = np.concatenate([q[:6], np.full(max(0, n - 6), q[6] / 2.0)])[:n]
            u.update_cfg(cfg)


def add_rig(server: viser.ViserServer) -> None:
    """The static parts of the rig: table top and the front camera (robot/piper/rig.py)."""
    from robot.piper import rig

    server.scene.add_box(
        "/rig/table", color=(205, 190, 160), dimensions=tuple(2 * rig.TABLE_HALF), position=tuple(rig.TABLE_CENTER),
        cast_shadow=False, receive_shadow=False,
    )
    # front camera: looking from FRONT_CAMERA_POS at FRONT_CAMERA_TARGET (z forward, y down in OpenCV terms)
    z = rig.FRONT_CAMERA_TARGET - rig.FRONT_CAMERA_POS
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(z, x), z])
    server.scene.add_camera_frustum(
        "/rig/front_camera",
        fov=np.deg2rad(rig.FRONT_CAMERA_FOVY),
        aspect=1.0,
        scale=0.04,
        color=(60, 60, 60),
        wxyz=viser.transforms.SO3.from_matrix(rot).wxyz,
        position=tuple(rig.FRONT_CAMERA_POS),
    )
    server.initial_camera.position = (1.25, 0.85, 0.95)
    server.initial_camera.look_at = (0.25, 0.0, 0.12)


BAD_NEWS = ("rejected", "malformed", "drop", "stale", "skip", "error", "overrun")  # counter names shown per node


def plot_data(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A plot's (x, y), never empty: viser's uPlot that was once given empty data stays blank on a page
    that is open while data arrives (seen with viser 1.1.1 in Chromium); one invisible NaN point avoids it."""
    if len(t) == 0:
        return np.zeros(1), np.full(1, np.nan)
    return t, y


def display_size(image: np.ndarray, min_width: int = 192) -> np.ndarray:
    """Small frames (96 px training size) repeated up by an integer factor so the page shows them at
    a readable size without blurring; larger frames pass unchanged."""
    k = -(-min_width // image.shape[1])  # ceil
    return image if k <= 1 else np.repeat(np.repeat(image, k, axis=0), k, axis=1)


def _jpeg_b64(image: np.ndarray, quality: int = 80) -> str:
    ok, buf = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return base64.b64encode(buf.tobytes()).decode("ascii")


class DashboardUI:
    """Owns the viser handles; ``refresh()`` runs on one thread (``run``), on every camera frame."""

    def __init__(
        self,
        server: viser.ViserServer,
        model: DashboardModel,
        controls: Controls,
        *,
        robot: str = "sim",
        tasks: tuple[str, ...] = (),
        arms: ArmsScene | None = None,
        clock: Callable[[], float] = time.monotonic,
        scene_hz: float = 15.0,
        stale_after: float = 2.0,
    ) -> None:
        self.server = server
        self.model = model
        self.controls = controls
        self.arms = arms
        self.clock = clock
        self.scene_hz = scene_hz  # arm poses in the 3D view; the cameras refresh at the full rate
        self.stale_after = stale_after  # s without executor status -> the banner says so
        self._drawn: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._thumb_b64: dict[tuple[int, float], str] = {}
        self._estop_state = ""
        self._cache_unmatched = False
        self._episode_md = None  # set with the simulator controls
        self.drawn = {cam: 0 for cam in CAMERAS}  # frames pushed to the page, per camera
        self._lock = threading.Lock()  # refresh() vs button callbacks touching the same handles

        gui = server.gui
        gui.configure_theme(control_width="large", show_share_button=False, brand_color=(40, 90, 230))
        server.scene.set_up_direction("+z")
        server.scene.configure_default_lights(cast_shadow=False)  # no shadows: cheap on any client
        add_rig(server)

        # --- right (main) panel: safety first, then health, then the controls
        self._estop_html = gui.add_html(self._estop_banner(None))
        gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP).on_click(
            lambda _: self._run(lambda: controls.estop(True))
        )
        gui.add_button("Release e-stop", color="gray").on_click(lambda _: self._run(lambda: controls.estop(False)))
        with gui.add_folder("Nodes", expand_by_default=True):
            self._nodes_html = gui.add_html(self._nodes_table(0.0))
        with gui.add_folder("Policy", expand_by_default=True):
            self._instruction = gui.add_text("Instruction", "")
            gui.add_button("Send instruction").on_click(
                lambda _: self._run(lambda: controls.set_instruction(self._instruction.value))
            )
            gui.add_button("Reset cache").on_click(lambda _: self._run(controls.reset_cache))
        if controls.sim_reset is not None:
            with gui.add_folder("Simulator", expand_by_default=True):
                self._task = gui.add_dropdown("Task", tasks or ("default",), initial_value=(tasks or ("default",))[0])
                self._seed = gui.add_number("Seed", 0, min=0, step=1)
                gui.add_button("Reset sim").on_click(
                    lambda _: self._run(lambda: controls.sim_reset(str(self._task.value), int(self._seed.value)))
                )
                self._episode_md = gui.add_markdown("No episode result yet.")
        self._message = gui.add_markdown(f"Robot namespace `{robot}`.")

        # --- left panel: cameras and the cache
        left = gui.add_panel()
        with left.add_tab("Policy view", viser.Icon.CAMERA):
            blank = np.zeros((48, 64, 3), dtype=np.uint8)
            self._cams = {cam: gui.add_image(blank, label=cam, format="jpeg", jpeg_quality=80) for cam in CAMERAS}
            self._cache_html = gui.add_html(self._cache_block([]))
        left.dock_left()
        left.set_width(340)

        # --- plots, below the controls
        plots = gui.add_panel()
        with plots.add_tab("Timing", viser.Icon.CHART_LINE):
            self._plots = {}
            for name, label in PLOTS.items():
                self._plots[name] = gui.add_uplot(
                    data=plot_data(np.zeros(0), np.zeros(0)),
                    series=(
                        viser.uplot.Series(label="t [s]"),
                        viser.uplot.Series(label=label, stroke="#2a5ae6", width=2),
                    ),
                    title=label,
                    scales={"x": {"time": False}},
                    axes=({}, {"size": 56}),  # room for 4-5 digit tick labels
                    aspect=3.2,
                )
        gui.main_panel.dock_right()
        plots.dock_below(gui.main_panel)

        # --- scene: chunk trajectories (current, previous faded) and the executed path
        empty = np.zeros((1, 2, 3), dtype=np.float32)
        self._lines = {}
        for which in ("previous", "current", "executed"):
            for arm in ("left", "right"):
                self._lines[which, arm] = server.scene.add_line_segments(
                    f"/chunk/{which}/{arm}", empty, (0, 0, 0),
                    thickness=0.008 if which == "current" else 0.004, visible=False,
                )

    # ---------------------------------------------------------------- controls
    def _run(self, fn: Callable[[], str]) -> None:
        try:
            msg = fn()
        except Exception as e:  # a failed command is shown, never crashes the page
            msg = f"**error:** {type(e).__name__}: {e}"
        self._message.content = str(msg)

    # ---------------------------------------------------------------- renderers
    @staticmethod
    def _estop_banner(latched: bool | None, hold: str | None = None) -> str:
        if latched is None:
            state, bg, text = "unknown", "#777", "EXECUTOR: NO STATUS"
        elif latched:
            state, bg, text = "latched", "#c8102e", "E-STOP LATCHED — press Release to re-arm"
        elif hold is not None:  # armed, but the task asked for a pause (the hold key)
            state, bg, text = "holding", "#b36b00", f"EXECUTOR HOLDING — {html.escape(hold)}"
        else:
            state, bg, text = "armed", "#1d8a3a", "EXECUTOR RUNNING"
        return (
            f'<div id="streampi-estop" data-estop="{state}" style="background:{bg};color:#fff;'
            f'font-weight:700;font-size:16px;padding:10px;border-radius:6px;text-align:center;margin:4px 8px">'
            f"{text}</div>"
        )

    def _thumb_src(self, t: Thumb) -> str:
        key = (t.seq, t.timestamp)
        if key not in self._thumb_b64:
            self._thumb_b64[key] = _jpeg_b64(t.image)
        return self._thumb_b64[key]

    def _cache_block(self, thumbs: list[Thumb]) -> str:
        cache = self.model.cache()
        cells = []
        for t in thumbs:
            if t.image is not None:
                img = f'<img src="data:image/jpeg;base64,{self._thumb_src(t)}" style="width:60px;display:block"/>'
            else:  # the frame behind this entry was never seen here (e.g. the dashboard started later)
                img = '<div style="width:60px;height:45px;background:#ccc"></div>'
            cells.append(
                f'<figure class="streampi-cache-thumb" data-seq="{t.seq}" style="margin:0;text-align:center;'
                f'font-size:10px">{img}<figcaption>#{t.seq}<br/>{format_age(t.age)}</figcaption></figure>'
            )
        for _ in range(max(0, cache.capacity - len(thumbs))):  # free slots: the memory filling up
            cells.append('<div style="width:60px;height:45px;border:1px dashed #999;box-sizing:border-box"></div>')
        live = {(t.seq, t.timestamp) for t in thumbs}
        self._thumb_b64 = {k: v for k, v in self._thumb_b64.items() if k in live}  # bounded memo
        kind = str(cache.extra.get("cache", cache.policy))  # "tumbling" | "sliding" | "none (scripted expert)"
        chunk, _ = self.model.chunks()
        chunk_txt = "" if chunk is None else html.escape(f" · chunks: {chunk.source}, H={len(chunk.actions)}")
        # the prompt the model encodes, which can differ from the Instruction box (a checkpoint runs with
        # its training instruction unless an operator overrides it)
        prompt = cache.extra.get("instruction")
        prompt_txt = "" if prompt is None else f'<br/><span class="streampi-prompt">prompt: <i>{html.escape(str(prompt))}</i></span>'
        return (
            f'<div id="streampi-cache" data-count="{len(thumbs)}" data-policy="{html.escape(kind)}" '
            f'style="padding:0 8px;font-size:12px"><div style="margin:4px 0"><b>KV cache: {html.escape(kind)}</b> · '
            f"{len(thumbs)}/{cache.capacity} units · last update: <b>{html.escape(cache.event or '—')}</b><br/>"
            f'<span style="color:#666">{html.escape(cache.policy)}{chunk_txt}</span>{prompt_txt}</div>'
            f'<div style="display:flex;flex-wrap:wrap;gap:4px">{"".join(cells)}</div>'
            f'<div style="color:#666;margin-top:2px">oldest → newest; age relative to the newest frame</div></div>'
        )

    def _nodes_table(self, now: float) -> str:
        rows = []
        for name, h in sorted(self.model.nodes().items()):
            dot = "#1d8a3a" if h.alive else "#c8102e"
            counters = {  # the bad-news counters of its heartbeat
                k: v for k, v in h.status.items()
                if isinstance(v, (int, float)) and not isinstance(v, bool) and v and any(w in k for w in BAD_NEWS)
            }
            extra = ", ".join(f"{k} {v:g}" for k, v in sorted(counters.items())) or ""
            rows.append(
                f'<tr data-node="{html.escape(name)}" data-alive="{int(h.alive)}">'
                f'<td><span style="color:{dot}">●</span> '
                f"{html.escape(name)}</td><td>{'up' if h.alive else 'DOWN'} {format_age(now - h.since)}</td>"
                f"<td>{max(0, h.appearances - 1)}</td><td>{html.escape(extra)}</td></tr>"
            )
        own = self.model.malformed()
        own_txt = ", ".join(f"{k}: {v}" for k, v in sorted(own.items())) or "none"
        return (
            '<div id="streampi-nodes" style="padding:0 8px;font-size:12px"><table style="width:100%">'
            "<tr><th align=left>node</th><th align=left>state</th><th align=left>restarts</th>"
            f"<th align=left>counters</th></tr>{''.join(rows) or '<tr><td colspan=4>no node seen yet</td></tr>'}"
            "</table>"
            f"<div>malformed messages seen here: {html.escape(own_txt)}</div></div>"
        )

    # ---------------------------------------------------------------- refresh
    def _changed(self, topic: str, versions: dict[str, int]) -> bool:
        v = versions.get(topic, 0)
        if self._drawn.get(topic) == v:
            return False
        self._drawn[topic] = v
        return True

    def _due(self, name: str, now: float, period: float) -> bool:
        if now - self._last.get(name, -np.inf) < period:
            return False
        self._last[name] = now
        return True

    def refresh(self) -> None:
        """Push every changed piece of state to the page (cheap when nothing changed)."""
        now = self.clock()
        v = self.model.versions()
        with self._lock:
            for cam, handle in self._cams.items():
                if self._changed(f"image/{cam}", v):
                    f = self.model.frame(cam)
                    if f is not None:
                        handle.image = display_size(f.image)
                        self.drawn[cam] += 1
            # the banner shows what the executor reports, and "no status" once its reports stop
            stale = not self.model.executor_age(now) < self.stale_after
            latched = None if stale else self.model.estop_latched()
            hold = None if stale else self.model.executor_hold()
            state = {None: "unknown", True: "latched", False: "armed"}[latched] + (f"/{hold}" if hold else "")
            if state != self._estop_state:
                self._estop_state = state
                self._estop_html.content = self._estop_banner(latched, hold)
            # redraw the cache on a change, when a frame arrives that an unmatched entry may be waiting
            # for (a cache status can overtake its frame), and once a second for the ages
            thumb_version = v.get(f"image/{self.model.config.thumb_camera}", 0)
            new_thumb = thumb_version != self._drawn.get("thumb_frame")
            if self._due("cache", now, 0.1) and (
                self._changed("cache", v) or (self._cache_unmatched and new_thumb) or self._due("cache_age", now, 1.0)
            ):
                self._drawn["thumb_frame"] = thumb_version
                thumbs = self.model.cache_thumbnails()
                self._cache_unmatched = any(t.image is None for t in thumbs)
                self._cache_html.content = self._cache_block(thumbs)
            if self.arms is not None and self._due("arms", now, 1 / self.scene_hz) and self._changed("state", v):
                self.arms.update(self.model.state())
            if self._changed("chunk", v):
                self._draw_chunks()
            if self._due("path", now, 0.1) and self._changed("path", v):
                self._draw_path()
            if self._due("plots", now, 0.25) and self._changed("plots", v):
                self._draw_plots(now)
            if self._due("nodes", now, 0.5):
                self._nodes_html.content = self._nodes_table(now)
                for cam, handle in self._cams.items():  # a frozen feed must not look live
                    label = f"{cam} (no new frame)" if self.model.camera_stale(cam, now) else cam
                    if handle.label != label:
                        handle.label = label
            if self._episode_md is not None and self._changed("episode", v):
                e = self.model.episode()
                self._episode_md.content = (
                    f"Last episode: `{e.get('task')}` seed {e.get('seed')}: "
                    f"**{'success' if e.get('success') else 'failure'}** ({e.get('reason')}, {e.get('steps')} steps)"
                )
            if self._changed("instruction", v):  # what the policy was last told, by anyone
                self._instruction.value = self.model.instruction()

    def _set_line(self, key: tuple[str, str], points: np.ndarray, colors: np.ndarray | None) -> None:
        handle = self._lines[key]
        if len(points) < 2:
            handle.visible = False
            return
        segs, cols = polyline_segments(points, colors)
        with self.server.atomic():
            handle.points = segs
            handle.colors = cols
            handle.visible = True

    def _draw_chunks(self) -> None:
        current, previous = self.model.chunks()
        for which, chunk, alpha in (("current", current, 1.0), ("previous", previous, 0.3)):
            for i, arm in enumerate(("left", "right")):
                if chunk is None or chunk.tips is None:
                    self._lines[which, arm].visible = False
                    continue
                pts = chunk.tips[:, i]  # (H, 3), coloured early -> late
                self._set_line((which, arm), pts, trajectory_colors(len(pts), alpha))

    def _draw_path(self) -> None:
        path = self.model.executed_path()
        for i, arm in enumerate(("left", "right")):
            pts = path[:, i] if len(path) else np.zeros((0, 3))
            self._set_line(("executed", arm), pts, np.full((len(pts), 3), 60, dtype=np.uint8))

    def _draw_plots(self, now: float) -> None:
        for name, handle in self._plots.items():
            t, y = self.model.series(name)
            handle.data = plot_data(t - now, y)  # seconds before now

    def run(self, stop: threading.Event, hz: float = 30.0) -> None:
        """Refresh loop; returns when ``stop`` is set. Wakes on every new camera frame (so none is
        skipped by aliasing against a fixed period) and at least ``hz`` times a second; at most
        ``4 * hz``. Errors are printed and the loop goes on. With no page open it pushes nothing: that
        cost ~40 % of a core in the live stack (posing the arms, queueing messages nobody reads); a page
        that opens later gets viser's kept scene, then everything that changed since on the next pass."""
        period = 1.0 / hz
        wake = self.model.frame_event
        while not stop.is_set():
            wake.wait(period)
            wake.clear()
            if not self.server.get_clients():
                continue
            t0 = time.monotonic()
            try:
                self.refresh()
            except Exception as e:  # keep the page alive; one bad frame must not end the dashboard
                print(f"dashboard: refresh failed: {type(e).__name__}: {e}", flush=True)
            stop.wait(max(0.0, period / 4 - (time.monotonic() - t0)))
