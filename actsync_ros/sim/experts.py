"""Scripted experts for Lift, Can and Square that behave like proficient human teleoperation.

Each episode draws an operator *style* (cruise speed, minimum approach speed, acceleration,
approach height, grasp offset, how close to the grasp point the gripper is closed, how long the
fingers must rest before lifting, place jitter, smooth operator noise). What makes such demos
useful for auditing and for behaviour cloning:

- every phase change is triggered by something a policy observes (distance of the end effector
  to the grasp point, finger width and its change, object height), never by a hidden timer;
- the approach keeps a minimum speed (an expert that creeps into its target teaches a policy to
  stall) and the gripper closes on arrival, while the arm is still moving;
- the noise is smooth (autocorrelated), as a person's hand drift is.

All experts act in robosuite's OSC_POSE delta space: ``action[:3]`` is a position delta (1.0 =
5 cm goal offset), ``action[3:6]`` an axis-angle delta in the robot base frame (1.0 = 0.5 rad),
``action[6]`` the gripper (+1 close, -1 open). The Panda's base is axis-aligned with the world in
all three tasks, so world-frame deltas are used as they are.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .env import SimError, task_env_name

__all__ = ["Style", "ScriptedExpert", "LiftExpert", "CanExpert", "SquareExpert", "make_expert",
           "EXPERTS"]

Obs = Mapping[str, np.ndarray]

#: fingers are "open" above this width (m) and "shut on nothing" below the lower one
_OPEN_WIDTH = 0.07
_EMPTY_WIDTH = 0.008
#: fingers that stop above this width rest on top of the part instead of around it
_BLOCKED_WIDTH = 0.06


@dataclass(frozen=True)
class Style:
    """One operator's way of doing the task, drawn per episode."""

    cruise: float        # action magnitude far from the target (0..1)
    min_speed: float     # action magnitude kept while approaching a grasp or place point
    gain: float          # action magnitude per metre of remaining distance (slow-down zone)
    accel: float         # largest increase of action magnitude per step
    rot_gain: float      # fraction of the orientation error corrected per step
    noise_sigma: float   # stationary std of the smooth operator noise (action units)
    noise_rho: float     # its per-step autocorrelation
    approach_height: float   # hover height above the grasp point before descending (m)
    hover_radius: float  # the hover point counts as reached within this distance (m)
    close_dist: float    # close the gripper when this close to the grasp point (m)
    grasp_offset: np.ndarray = field(repr=False)  # (3,) offset of the grasp point (m)
    dwell: int = 1       # steps the fingers must rest (width unchanged) before lifting
    lift_height: float = 0.15  # how high to lift (m above the grasp point)
    place_jitter: np.ndarray = field(default_factory=lambda: np.zeros(2), repr=False)
    release_height: float = 0.05  # above the place point where the object is let go (m)

    @classmethod
    def draw(cls, rng: np.random.Generator,
             ranges: Mapping[str, tuple[float, float]] | None = None) -> Style:
        """One style; ``ranges`` replaces the default (low, high) of named fields. The fields
        are drawn in the same order whatever the ranges, so the draws before a changed field
        are the default ones (a one-value ``dwell`` range draws nothing, which moves the draws
        after it)."""
        r = {**_STYLE_RANGES, **(ranges or {})}
        unknown = set(r) - set(_STYLE_RANGES)
        if unknown:
            raise SimError(f"unknown style field(s) {', '.join(sorted(unknown))}")

        def u(name: str, size: int | None = None) -> Any:
            return rng.uniform(*r[name], size)

        return cls(
            cruise=u("cruise"), min_speed=u("min_speed"), gain=u("gain"), accel=u("accel"),
            rot_gain=u("rot_gain"), noise_sigma=u("noise_sigma"), noise_rho=u("noise_rho"),
            approach_height=u("approach_height"), hover_radius=u("hover_radius"),
            close_dist=u("close_dist"),
            grasp_offset=np.r_[u("grasp_offset_xy", 2), u("grasp_offset_z")],
            dwell=int(rng.integers(int(r["dwell"][0]), int(r["dwell"][1]))),
            lift_height=u("lift_height"), place_jitter=u("place_jitter", 2),
            release_height=u("release_height"),
        )


#: (low, high) of every drawn style field (``dwell``: integers, high excluded)
_STYLE_RANGES: dict[str, tuple[float, float]] = {
    "cruise": (0.7, 1.0), "min_speed": (0.4, 0.65), "gain": (8.0, 14.0),
    "accel": (0.08, 0.2), "rot_gain": (0.4, 0.7), "noise_sigma": (0.04, 0.12),
    "noise_rho": (0.75, 0.93), "approach_height": (0.04, 0.10),
    "hover_radius": (0.015, 0.03), "close_dist": (0.006, 0.014),
    "grasp_offset_xy": (-0.004, 0.004), "grasp_offset_z": (-0.004, 0.004), "dwell": (1, 4),
    "lift_height": (0.10, 0.18), "place_jitter": (-0.015, 0.015),
    "release_height": (0.02, 0.05),
}


def _yaw_matrix(yaw: float) -> np.ndarray:
    """Gripper pointing straight down with its closing axis (site x) at ``yaw`` in the world."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def _wrap(angle: float, period: float) -> float:
    """``angle`` wrapped into [-period/2, period/2)."""
    return float((angle + period / 2) % period - period / 2)


def _yaw_of(quat_xyzw: np.ndarray, axis: int = 0) -> float:
    m = Rotation.from_quat(quat_xyzw).as_matrix()
    return float(np.arctan2(m[1, axis], m[0, axis]))


class ScriptedExpert:
    """A phase machine over observations; subclasses give the task's phases.

    ``act(obs)`` takes robosuite's raw observation dict (before the action) and returns the
    7-d action. ``phase`` names the current phase, ``done`` is set once the expert has nothing
    left to do (the episode runner stops on task success anyway).
    """

    #: the grasp yaw repeats every ``yaw_period`` radians (symmetry of the grasped part)
    yaw_period = np.pi
    #: the task's own (low, high) for style fields (``Style.draw``)
    style_ranges: Mapping[str, tuple[float, float]] = {}

    def __init__(self, rng: np.random.Generator, style: Style | None = None) -> None:
        self.rng = rng
        self.style = style or Style.draw(rng, self.style_ranges)
        self.phase = "reach"
        self._mag = 0.0
        self._noise = np.zeros(6)
        self._width_prev: float | None = None
        self._still = 0
        self._grasp_yaw: float | None = None
        self._in_phase = 0  # steps spent in the current phase (a guard, never a trigger)
        self.retries = 0

    # ---- helpers shared by all tasks -------------------------------------------------------
    @staticmethod
    def eef(obs: Obs) -> np.ndarray:
        return np.asarray(obs["robot0_eef_pos"], dtype=np.float64)

    @staticmethod
    def width(obs: Obs) -> float:
        q = np.asarray(obs["robot0_gripper_qpos"], dtype=np.float64)
        return float(q[0] - q[1])

    def _noise_step(self) -> np.ndarray:
        st = self.style
        self._noise = (st.noise_rho * self._noise + st.noise_sigma
                       * np.sqrt(1.0 - st.noise_rho ** 2) * self.rng.standard_normal(6))
        return self._noise

    def _target_yaw(self, obs: Obs, wanted: float) -> float:
        """The grasp yaw equivalent to ``wanted`` (by symmetry) nearest the current yaw."""
        cur = _yaw_of(obs["robot0_eef_quat_site"])
        return cur + _wrap(wanted - cur, self.yaw_period)

    def move(self, obs: Obs, target: np.ndarray, yaw: float | None, grip: float,
             keep_speed: bool) -> np.ndarray:
        """Action toward ``target`` with the gripper pointing down at ``yaw`` (None: keep).
        ``keep_speed`` keeps at least the style's minimum speed (approach and arrive at speed);
        otherwise the command shrinks with the distance (holding a pose)."""
        st = self.style
        delta = np.asarray(target, dtype=np.float64) - self.eef(obs)
        dist = float(np.linalg.norm(delta))
        mag = min(st.cruise, st.gain * dist)
        if keep_speed:
            mag = max(mag, st.min_speed)
        mag = min(mag, self._mag + st.accel)
        self._mag = mag
        pos = delta / dist * mag if dist > 1e-9 else np.zeros(3)
        cur = Rotation.from_quat(obs["robot0_eef_quat_site"])
        if yaw is None:
            yaw = _yaw_of(obs["robot0_eef_quat_site"])
        err = (Rotation.from_matrix(_yaw_matrix(yaw)) * cur.inv()).as_rotvec()
        rot = np.clip(st.rot_gain * err / 0.5, -0.6, 0.6)
        noise = self._noise_step()
        act = np.r_[pos + noise[:3], rot + 0.3 * noise[3:], grip]
        return np.clip(act, -1.0, 1.0)

    def fingers_settled(self, obs: Obs) -> bool:
        """Fingers closing on something: width stopped shrinking for ``dwell`` steps."""
        w = self.width(obs)
        prev, self._width_prev = self._width_prev, w
        if prev is not None and abs(prev - w) < 4e-4 and (w < _OPEN_WIDTH or self._in_phase > 4):
            self._still += 1
        else:
            self._still = 0
        return self._still >= self.style.dwell

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self._still = 0
        self._width_prev = None
        self._in_phase = 0

    def grasp_lost(self, obs: Obs) -> bool:
        return self.width(obs) < _EMPTY_WIDTH

    # ---- the common pick sequence ----------------------------------------------------------
    def pick(self, obs: Obs, grasp: np.ndarray, yaw: float) -> np.ndarray | None:
        """Reach, descend, close: returns the action while picking, None once grasped."""
        st = self.style
        if self._grasp_yaw is None or self.phase == "reach":
            self._grasp_yaw = self._target_yaw(obs, yaw)
        grasp = grasp + st.grasp_offset
        if self.phase == "reach":
            hover = grasp + np.r_[0.0, 0.0, st.approach_height]
            if np.linalg.norm(hover - self.eef(obs)) < st.hover_radius:
                self.set_phase("descend")
            else:
                return self.move(obs, hover, self._grasp_yaw, -1.0, keep_speed=True)
        if self.phase == "descend":
            e = self.eef(obs)
            if np.linalg.norm(grasp - e) < st.close_dist or e[2] < grasp[2] + 0.002:
                self.set_phase("close")
            else:
                return self.move(obs, grasp, self._grasp_yaw, -1.0, keep_speed=True)
        if self.phase == "close":
            self._in_phase += 1
            if self.fingers_settled(obs):
                if self.grasp_lost(obs) or self.width(obs) > _BLOCKED_WIDTH:
                    # closed on nothing, or the fingers rest on top of the part: try again
                    self.retries += 1
                    self.set_phase("reach")
                    return self.move(obs, self.eef(obs), None, -1.0, keep_speed=False)
                self.set_phase("lift")
                return None
            self._mag = 0.0
            return self.move(obs, self.eef(obs), self._grasp_yaw, 1.0, keep_speed=False)
        return None

    def check_holding(self, obs: Obs) -> bool:
        """During transport: if the fingers shut on nothing, start over (returns False)."""
        if self.grasp_lost(obs):
            self.retries += 1
            self.set_phase("reach")
            return False
        return True

    def act(self, obs: Obs) -> np.ndarray:
        raise NotImplementedError


class LiftExpert(ScriptedExpert):
    """Grasp the cube from above, aligned with a face, and lift it.

    ``regrasps`` > 0 makes the operator re-grasp that many times before the final lift: raise
    the cube a little (below the success height), set it down, open, back off to the hover
    height and grasp again. The gripper then opens and closes several times per episode
    while the arm moves in between, which is what a per-channel audit of the gripper needs.
    The re-grasp moves draw from the expert's generator only when they happen, so
    ``regrasps=0`` runs exactly as before."""

    yaw_period = np.pi / 2
    #: the re-grasp raise (m) stays well below Lift's success height (the cube 4 cm above
    #: the table, 2 cm above where it rests)
    regrasp_raise = (0.005, 0.010)

    def __init__(self, rng: np.random.Generator, style: Style | None = None,
                 regrasps: int = 0) -> None:
        super().__init__(rng, style)
        if regrasps < 0:
            raise SimError(f"regrasps must be >= 0, got {regrasps}")
        self.regrasps_left = int(regrasps)
        self.grasps = 0
        self._grasp_z = 0.0
        self._raise = 0.0

    def act(self, obs: Obs) -> np.ndarray:
        cube = np.asarray(obs["cube_pos"], dtype=np.float64)
        if self.phase in ("reach", "descend", "close"):
            # closing axis along a cube face normal (cube x axis, modulo 90 degrees)
            a = self.pick(obs, cube, _yaw_of(obs["cube_quat"]))
            if a is not None:
                return a
            self.grasps += 1
            if self.regrasps_left > 0:
                self._grasp_z = float(self.eef(obs)[2])
                self._raise = float(self.rng.uniform(*self.regrasp_raise))
                self.set_phase("raise")
        if self.phase in ("raise", "set_down", "release", "back_off"):
            a = self._regrasp(obs, cube)
            if a is not None:
                return a
        if not self.check_holding(obs):
            return self.move(obs, self.eef(obs), None, -1.0, keep_speed=False)
        top = cube + np.r_[0.0, 0.0, self.style.lift_height]
        top[:2] = self.eef(obs)[:2]
        return self.move(obs, top, self._grasp_yaw, 1.0, keep_speed=False)

    def _regrasp(self, obs: Obs, cube: np.ndarray) -> np.ndarray | None:
        """One re-grasp cycle; None when it hands back to the pick sequence."""
        eef = self.eef(obs)
        if self.phase == "raise":
            if not self.check_holding(obs):
                return self.move(obs, eef, None, -1.0, keep_speed=False)
            if eef[2] > self._grasp_z + self._raise - 0.002:
                self.set_phase("set_down")
            else:
                up = np.r_[eef[:2], self._grasp_z + self._raise]
                return self.move(obs, up, self._grasp_yaw, 1.0, keep_speed=False)
        if self.phase == "set_down":
            if eef[2] < self._grasp_z + 0.003:
                self.set_phase("release")
            else:
                down = np.r_[eef[:2], self._grasp_z]
                return self.move(obs, down, self._grasp_yaw, 1.0, keep_speed=False)
        if self.phase == "release":
            if self.width(obs) > _OPEN_WIDTH * 0.8:
                self.set_phase("back_off")
            else:
                self._mag = 0.0
                return self.move(obs, eef, None, -1.0, keep_speed=False)
        hover = cube + self.style.grasp_offset + np.r_[0.0, 0.0, self.style.approach_height]
        if np.linalg.norm(hover - eef) < self.style.hover_radius:
            self.regrasps_left -= 1
            self.set_phase("descend")  # the pick sequence grasps again from the hover point
            a = self.pick(obs, cube, _yaw_of(obs["cube_quat"]))
            return a if a is not None else self.move(obs, eef, None, -1.0, keep_speed=False)
        return self.move(obs, hover, self._grasp_yaw, -1.0, keep_speed=True)


class _PlaceExpert(ScriptedExpert):
    """Pick a part, carry it above a place point, lower it and let go, then back off."""

    carry_height = 0.0   # world z to carry the object at (set by subclasses)
    carry_radius = 0.012  # the point above the place point counts as reached within this (m)
    carry_keep_speed = False  # arrive above the place point at speed (no fine alignment)

    def part(self, obs: Obs) -> np.ndarray:
        """The controlled point of the held object (world)."""
        raise NotImplementedError

    def grasp_pose(self, obs: Obs) -> tuple[np.ndarray, float]:
        raise NotImplementedError

    def place_point(self, obs: Obs) -> np.ndarray:
        """Where ``part`` should be when released (world)."""
        raise NotImplementedError

    def carry_yaw(self, obs: Obs) -> float | None:
        return self._grasp_yaw

    def aligned(self, obs: Obs) -> bool:
        return True

    def act(self, obs: Obs) -> np.ndarray:
        st = self.style
        if self.phase in ("reach", "descend", "close"):
            grasp, yaw = self.grasp_pose(obs)
            a = self.pick(obs, grasp, yaw)
            if a is not None:
                return a
        eef = self.eef(obs)
        if self.phase in ("lift", "carry", "lower") and not self.check_holding(obs):
            return self.move(obs, eef, None, -1.0, keep_speed=False)
        place = self.place_point(obs)
        # where the end effector must be for the part to reach a point: keep the grasp offset
        offset = eef - self.part(obs)
        if self.phase == "lift":
            if eef[2] > self.carry_height - 0.03:
                self.set_phase("carry")
            else:
                up = np.r_[eef[:2], self.carry_height]
                return self.move(obs, up, self._grasp_yaw, 1.0, keep_speed=True)
        if self.phase == "carry":
            above = np.r_[place[:2] + offset[:2], self.carry_height]
            if np.linalg.norm(above - eef) < self.carry_radius and self.aligned(obs):
                self.set_phase("lower")
            else:
                return self.move(obs, above, self.carry_yaw(obs), 1.0,
                                 keep_speed=self.carry_keep_speed)
        if self.phase == "lower":
            release = place + offset + np.r_[0.0, 0.0, st.release_height]
            if eef[2] < release[2] + 0.004:
                self.set_phase("release")
            else:
                return self.move(obs, release, self.carry_yaw(obs), 1.0, keep_speed=True)
        if self.phase == "release":
            if self.width(obs) > _OPEN_WIDTH * 0.8:
                self.set_phase("retreat")
            else:
                self._mag = 0.0
                return self.move(obs, eef, None, -1.0, keep_speed=False)
        # retreat: straight up, open
        return self.move(obs, np.r_[eef[:2], self.carry_height + 0.05], None, -1.0,
                         keep_speed=True)


class CanExpert(_PlaceExpert):
    """PickPlaceCan: pick the can from the left bin and put it in its quadrant of the right."""

    carry_height = 1.02
    carry_radius = 0.02
    carry_keep_speed = True
    yaw_period = np.pi  # any yaw grasps a can; keep the current one, slightly perturbed
    #: the can's target quadrant of the right bin: its corner nearest the robot, and the
    #: place point's offset from it (the far side of the quadrant is out of the arm's reach)
    near_corner = np.array([0.1, 0.28, 0.8])
    corner_offset = np.array([0.06, 0.07])
    #: an operator who comes down onto the can at speed and lifts as soon as the fingers
    #: have closed. With the default ranges the approach slowed to ~4 mm per step, so four
    #: steps before the close the fingers were already at the can's rim and a policy that
    #: closes four steps early still held the can (docs/validation.md, "Why Can was barely
    #: hurt")
    style_ranges = {"min_speed": (0.75, 0.95), "gain": (14.0, 20.0), "accel": (0.15, 0.3),
                    "dwell": (1, 2)}

    def __init__(self, rng: np.random.Generator, style: Style | None = None,
                 near_corner: np.ndarray | None = None) -> None:
        super().__init__(rng, style)
        self._yaw_jitter = float(rng.uniform(-0.3, 0.3))
        if near_corner is not None:
            self.near_corner = np.asarray(near_corner, dtype=np.float64)

    def part(self, obs: Obs) -> np.ndarray:
        return np.asarray(obs["Can_pos"], dtype=np.float64)

    def grasp_pose(self, obs: Obs) -> tuple[np.ndarray, float]:
        yaw = self._grasp_yaw if self._grasp_yaw is not None else (
            _yaw_of(obs["robot0_eef_quat_site"]) + self._yaw_jitter)
        return self.part(obs) + np.r_[0.0, 0.0, 0.01], yaw

    def place_point(self, obs: Obs) -> np.ndarray:
        return np.r_[self.near_corner[:2] + self.corner_offset + self.style.place_jitter,
                     self.near_corner[2] + 0.07]


class SquareExpert(_PlaceExpert):
    """NutAssemblySquare: grasp the nut's handle, carry it over the square peg with the hole
    aligned to the peg, lower it around the peg and let go."""

    carry_height = 1.03
    yaw_period = np.pi  # the handle is symmetric under a half turn of the gripper
    #: grasp point along the nut's x axis: the handle site is at 0.054, the handle runs from
    #: 0.029 to 0.079; a little outward keeps the fingers clear of the ring
    handle_offset = 0.060

    def __init__(self, rng: np.random.Generator, style: Style | None = None,
                 peg: np.ndarray | None = None) -> None:
        super().__init__(rng, style)
        self._peg = np.array([0.23, 0.1, 0.85]) if peg is None else peg
        self._carry_nut_yaw: float | None = None

    def part(self, obs: Obs) -> np.ndarray:
        return np.asarray(obs["SquareNut_pos"], dtype=np.float64)

    def nut_yaw(self, obs: Obs) -> float:
        return _yaw_of(obs["SquareNut_quat"])

    def grasp_pose(self, obs: Obs) -> tuple[np.ndarray, float]:
        yaw = self.nut_yaw(obs)
        handle = self.part(obs) + self.handle_offset * np.r_[np.cos(yaw), np.sin(yaw), 0.0]
        # close across the handle's width: closing axis along the nut's y axis
        return handle, yaw + np.pi / 2

    def place_point(self, obs: Obs) -> np.ndarray:
        return np.r_[self._peg[:2] + 0.2 * self.style.place_jitter, 0.90]

    def _yaw_error(self, obs: Obs) -> float:
        """Turn still needed for the hole to line up with the square peg. The handle is turned
        to point sideways or back toward the robot (never away: the peg is near the edge of
        the arm's reach); the choice is made once, when the carry starts."""
        yaw = self.nut_yaw(obs)
        if self.phase != "carry" and self.phase != "lower":
            self._carry_nut_yaw = None
        elif self._carry_nut_yaw is None:
            options = (np.pi / 2, np.pi, -np.pi / 2)
            self._carry_nut_yaw = min(options, key=lambda o: abs(_wrap(o - yaw, 2 * np.pi)))
        if self._carry_nut_yaw is None:
            return _wrap(-yaw, np.pi / 2)
        return _wrap(self._carry_nut_yaw - yaw, 2 * np.pi)

    def carry_yaw(self, obs: Obs) -> float | None:
        # turning the gripper turns the nut by the same angle
        return _yaw_of(obs["robot0_eef_quat_site"]) + self._yaw_error(obs)

    def aligned(self, obs: Obs) -> bool:
        return abs(self._yaw_error(obs)) < 0.12


EXPERTS: dict[str, type[ScriptedExpert]] = {
    "Lift": LiftExpert, "PickPlaceCan": CanExpert, "NutAssemblySquare": SquareExpert}


def make_expert(task: str, rng: np.random.Generator, env: object | None = None,
                regrasps: int = 0) -> ScriptedExpert:
    """The scripted expert for ``task``; with ``env`` the fixed scene geometry (target bin,
    peg) is read from it instead of the defaults. ``regrasps`` (Lift only): re-grasp the
    cube that many times before the final lift."""
    name = task_env_name(task)
    if name not in EXPERTS:
        raise SimError(f"no scripted expert for {task!r}")
    if regrasps and name != "Lift":
        raise SimError(f"regrasps is available for the Lift task only, not {task}")
    if name == "Lift":
        return LiftExpert(rng, regrasps=regrasps)
    if env is not None and name == "PickPlaceCan":
        center = np.asarray(env.target_bin_placements[env.object_to_id["can"]])  # type: ignore[attr-defined]
        quarter = np.r_[np.asarray(env.bin_size[:2]) / 4.0, 0.0]  # type: ignore[attr-defined]
        return CanExpert(rng, near_corner=center - quarter)
    if env is not None and name == "NutAssemblySquare":
        peg = np.asarray(env.sim.data.body_xpos[env.peg1_body_id])  # type: ignore[attr-defined]
        return SquareExpert(rng, peg=peg)
    return EXPERTS[name](rng)
