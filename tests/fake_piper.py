"""A small fake PiPER firmware on python-can's virtual bus, for testing the driver without hardware.

It listens on a virtual channel for the frames the SDK sends and answers like the arm: periodic
joint (0x2A5-0x2A7), gripper (0x2A8), status (0x2A1) and per-motor low-speed (0x261-0x266) frames.
Joint targets are tracked instantly (an ideal servo) when the motors are enabled, the arm is in CAN
control mode and not e-stopped. Every received frame is kept in ``received`` for assertions.
Encodings follow piper-sdk 0.6's parser: big-endian, joints as two int32 [0.001 deg] per frame.
"""
from __future__ import annotations

import struct
import threading
import time

import can

JOINT_CTRL = (0x155, 0x156, 0x157)
JOINT_FEEDBACK = (0x2A5, 0x2A6, 0x2A7)
GRIPPER_CTRL, GRIPPER_FEEDBACK = 0x159, 0x2A8
MOTION_CTRL_1, MOTION_CTRL_2, STATUS = 0x150, 0x151, 0x2A1
ENABLE = 0x471
LOW_SPEED = tuple(range(0x261, 0x267))


class FakePiper:
    def __init__(self, channel: str, rate_hz: float = 200.0, joints_mdeg: list[int] | None = None, gripper_um: int = 0):
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.joints = list(joints_mdeg or [0, 0, 0, 0, 0, 0])  # 0.001 deg
        self.gripper = int(gripper_um)  # 0.001 mm
        self.gripper_effort = 0
        self.enabled = [False] * 7  # motors 1..6, then the gripper
        self.estopped = False
        self.ctrl_mode = 0x00
        self.move_mode = 0x00
        self.speed_rate = 0
        self.received: list[tuple[int, bytes, float]] = []  # (id, data, time.monotonic())
        self._lock = threading.Lock()
        self._period = 1.0 / rate_hz
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._rx, self._tx)]
        for t in self._threads:
            t.start()

    # --- what the test asks -----------------------------------------------------------------
    def frames(self, *ids: int) -> list[tuple[int, bytes]]:
        with self._lock:
            return [(i, d) for i, d, _ in self.received if not ids or i in ids]

    def wait_for(self, arb_id: int, count: int = 1, timeout: float = 2.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if len(self.frames(arb_id)) >= count:
                return True
            time.sleep(0.005)
        return False

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        self.bus.shutdown()

    # --- firmware ---------------------------------------------------------------------------
    def _rx(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.02)
            if msg is None:
                continue
            data = bytes(msg.data)
            with self._lock:
                self.received.append((msg.arbitration_id, data, time.monotonic()))
                self._handle(msg.arbitration_id, data)

    def _handle(self, arb_id: int, data: bytes) -> None:
        if arb_id == ENABLE:
            motor, flag = data[0], data[1]
            targets = range(7) if motor in (7, 0xFF) else [motor - 1]
            for m in targets:
                self.enabled[m] = flag == 0x02
        elif arb_id == MOTION_CTRL_2:
            self.ctrl_mode, self.move_mode, self.speed_rate = data[0], data[1], data[2]
        elif arb_id == MOTION_CTRL_1:
            if data[0] == 0x01:
                self.estopped = True
            elif data[0] == 0x02:
                self.estopped = False
                self.enabled = [False] * 7  # resume resets the controller: enable again
        elif arb_id in JOINT_CTRL and self._moving():
            k = JOINT_CTRL.index(arb_id)
            self.joints[2 * k], self.joints[2 * k + 1] = struct.unpack(">ii", data[:8])
        elif arb_id == GRIPPER_CTRL:
            angle, effort, code = struct.unpack(">iHB", data[:7])
            self.enabled[6] = code in (0x01, 0x03)
            if self.enabled[6] and not self.estopped:
                self.gripper, self.gripper_effort = angle, effort

    def _moving(self) -> bool:
        return all(self.enabled[:6]) and self.ctrl_mode == 0x01 and not self.estopped

    def _tx(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                frames = self._feedback_frames()
            for arb_id, data in frames:
                try:
                    self.bus.send(can.Message(arbitration_id=arb_id, data=data, is_extended_id=False))
                except can.CanError:
                    pass
            self._stop.wait(self._period)

    def _feedback_frames(self) -> list[tuple[int, bytes]]:
        out = []
        status = 0x01 if self.estopped else 0x00
        out.append((STATUS, struct.pack(">BBBBBBH", self.ctrl_mode, status, self.move_mode, 0, 0, 0, 0)))
        for k, arb_id in enumerate(JOINT_FEEDBACK):
            out.append((arb_id, struct.pack(">ii", self.joints[2 * k], self.joints[2 * k + 1])))
        g_status = 0x40 if self.enabled[6] else 0x00  # bit 6: driver enabled
        out.append((GRIPPER_FEEDBACK, struct.pack(">ihBB", self.gripper, self.gripper_effort, g_status, 0)))
        for m, arb_id in enumerate(LOW_SPEED):
            foc = 0x40 if self.enabled[m] else 0x00
            out.append((arb_id, struct.pack(">HhbBH", 240, 30, 30, foc, 0)))
        return out
