"""``PiperArm``: one real AgileX PiPER over CAN through ``piper_sdk.C_PiperInterface_V2``.

Units on the wire (piper-sdk 0.6): joints in 0.001 deg (int32), gripper opening in 0.001 mm
(int32), gripper effort in 0.001 N*m. Frames this driver sends: enable/disable 0x471, motion-control
mode 0x151 (CAN control, MOVE J, speed rate), joint targets 0x155-0x157, gripper 0x159,
e-stop/resume 0x150. It reads joint feedback 0x2A5-0x2A7, gripper 0x2A8, status 0x2A1 and the
per-motor low-speed frames 0x261-0x266 (enable bits), decoded by the SDK's reader thread.

The SDK keeps one interface object per CAN channel name (a singleton): one PiperArm per port.
Without hardware, ``bustype="virtual"`` runs the same code path on python-can's virtual bus
(``tests/fake_piper.py`` answers as the firmware would).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from robot.arm import ArmFeedback, check_command
from robot.piper import params

RAD_TO_MDEG = 180_000.0 / math.pi  # rad -> 0.001 deg
M_TO_UM = 1_000_000.0  # m -> 0.001 mm
ARM_STATUS = {  # 0x2A1 byte 1, from the SDK's documentation of GetArmStatus
    0x00: "",
    0x01: "emergency stop",
    0x02: "no solution",
    0x03: "singularity",
    0x04: "target angle out of limits",
    0x05: "joint communication error",
    0x06: "joint brake not released",
    0x07: "collision",
    0x08: "overspeed while teaching",
    0x09: "joint status error",
    0x0A: "other error",
}


def rad_to_wire(q6: np.ndarray) -> list[int]:
    return [int(round(float(x) * RAD_TO_MDEG)) for x in q6]


def wire_to_rad(values: list[int]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64) / RAD_TO_MDEG


class PiperArm:
    def __init__(
        self,
        can_port: str = "can0",
        name: str = "left",
        *,
        bustype: str = "socketcan",
        speed_rate: int = 100,  # MOVE J speed percentage, 0..100
        gripper_effort: int = 1000,  # 0.001 N*m
        mode_refresh: float = 0.1,  # [s] resend the motion-control mode this often while commanding
        check_port: bool = True,  # let the SDK check the socketcan port exists / is up
    ) -> None:
        if not 0 <= speed_rate <= 100:
            raise ValueError("speed_rate must be 0..100")
        self.name = name
        self.can_port = can_port
        self.bustype = bustype
        self.speed_rate = int(speed_rate)
        self.gripper_effort = int(gripper_effort)
        self.mode_refresh = mode_refresh
        self.check_port = check_port and bustype == "socketcan"
        self.lower, self.upper = params.arm_lower(), params.arm_upper()
        self._piper = None
        self._lock = threading.Lock()
        self._estopped = False
        self._last_mode = -math.inf
        self._gripper_cmd = 0
        self.sent_commands = 0
        self.ignored_commands = 0

    # ------------------------------------------------------------------ connection
    def connect(self) -> "PiperArm":
        from piper_sdk import C_PiperInterface_V2

        piper = C_PiperInterface_V2(self.can_port, judge_flag=False, can_auto_init=False)
        piper.CreateCanBus(self.can_port, bustype=self.bustype, judge_flag=self.check_port)
        piper.ConnectPort()  # starts the SDK's reader thread
        self._piper = piper
        return self

    def close(self) -> None:
        if self._piper is not None:
            self._piper.DisconnectPort()
            self._piper = None

    def _sdk(self):
        if self._piper is None:
            raise RuntimeError(f"PiperArm {self.name!r} on {self.can_port}: call connect() first")
        return self._piper

    # ------------------------------------------------------------------ Arm protocol
    def enable(self, timeout: float = 2.0) -> bool:
        """Enable all motors and the gripper (holding its current opening), then CAN joint mode."""
        piper = self._sdk()
        deadline = time.monotonic() + timeout
        # Hold the gripper where it is: that needs its feedback first (0 would close it).
        while piper.GetArmGripperMsgs().time_stamp == 0 or piper.GetArmJointMsgs().time_stamp == 0:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        while True:
            piper.EnableArm(7)
            self._gripper_cmd = max(int(piper.GetArmGripperMsgs().gripper_state.grippers_angle), 0)
            piper.GripperCtrl(self._gripper_cmd, self.gripper_effort, 0x01, 0)
            if all(piper.GetArmEnableStatus()):
                break
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        self._send_mode()
        return True

    def disable(self) -> None:
        piper = self._sdk()
        piper.DisableArm(7)
        piper.GripperCtrl(self._gripper_cmd, 0, 0x00, 0)

    def command(self, q7: np.ndarray) -> None:
        q = check_command(q7, self.lower, self.upper)
        if self._estopped:
            self.ignored_commands += 1
            return
        piper = self._sdk()
        with self._lock:
            if time.monotonic() - self._last_mode > self.mode_refresh:
                self._send_mode()
            piper.JointCtrl(*rad_to_wire(q[:6]))
            self._gripper_cmd = int(round(q[6] * M_TO_UM))
            piper.GripperCtrl(self._gripper_cmd, self.gripper_effort, 0x01, 0)
            self.sent_commands += 1

    def read(self) -> ArmFeedback:
        """Latest decoded feedback; positions are NaN until the first joint frames arrived."""
        piper = self._sdk()
        j = piper.GetArmJointMsgs()
        g = piper.GetArmGripperMsgs()
        s = j.joint_state
        q = wire_to_rad([s.joint_1, s.joint_2, s.joint_3, s.joint_4, s.joint_5, s.joint_6])
        pos = np.append(q, g.gripper_state.grippers_angle / M_TO_UM)
        if j.time_stamp == 0:
            pos[:] = np.nan  # never heard from the arm: must not look like the zero pose
        # The SDK stamps frames on the wall clock; the stack runs on time.monotonic().
        stamp = max(j.time_stamp, g.time_stamp) - (time.time() - time.monotonic())
        code = piper.GetArmStatus().arm_status.arm_status
        return ArmFeedback(
            position=pos,
            timestamp=stamp,
            enabled=all(piper.GetArmEnableStatus()),
            estopped=self._estopped or code == 0x01,
            error=ARM_STATUS.get(code, f"status 0x{code:02X}"),
            extra={"joint_hz": j.Hz, "gripper_hz": g.Hz, "gripper_effort": g.gripper_state.grippers_effort / 1000.0},
        )

    def estop(self) -> None:
        self._estopped = True
        self._sdk().EmergencyStop(0x01)

    def resume(self) -> None:
        """Release the firmware e-stop (0x150 byte 0 = 0x02). On the PiPER this is the same frame
        as ``ResetPiper``: the arm drops power and clears its errors, so support it first, then
        ``enable()`` again."""
        self._sdk().EmergencyStop(0x02)
        self._estopped = False
        self._last_mode = -math.inf

    def _send_mode(self) -> None:
        # ctrl_mode 0x01 = CAN command control, move_mode 0x01 = MOVE J, position-velocity (not MIT)
        self._sdk().ModeCtrl(0x01, 0x01, self.speed_rate, 0x00)
        self._last_mode = time.monotonic()
