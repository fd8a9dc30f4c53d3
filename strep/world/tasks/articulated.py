"""Articulated tasks: drawer matching (full_6D_pose) and microwave opening (axis).

The manipulated object is one moving part of a fixture: the upper drawer of a cabinet
(a prismatic joint along the cabinet's outward front normal) or a microwave door (a
revolute joint about its vertical hinge). A fixture frame ``T_world_fixture`` has x =
outward front normal, z = up, origin at the bottom centre of its front face. The hand
reaches the handle while the part rests, then pulls or swings it; the motion is the
joint's exactly (rails and hinges do not tremble).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from strep.geometry.target import matrix_to_pose
from strep.skill.models import TargetGeometry
from strep.vocab import MotionSource, Pointing, Reference
from strep.world.bodies import Body, Part, make_T
from strep.world.motion import Script, min_jerk
from strep.world.tasks.base import (
    Demo,
    GraspSpec,
    Layout,
    PhasePolicy,
    T_tcp,
    TargetCues,
    Task,
    full_tracking,
    table_body,
)
from strep.world.texture import Texture

# ------------------------------------------------------------------------ cabinet

CAB_DEPTH, CAB_WIDTH, CAB_HEIGHT = 0.30, 0.38, 0.30
DRAWER_W, DRAWER_H, FRONT_T = 0.34, 0.12, 0.02
UPPER_Z, LOWER_Z = 0.225, 0.085
HANDLE_X = FRONT_T / 2 + 0.025


def cabinet_body() -> Body:
    tex = Texture((0.35, 0.22, 0.14), (0.55, 0.38, 0.25), seed=41, scales=(0.05, 0.012, 0.004))
    return Body(
        "cabinet",
        "cabinet",
        (
            Part(
                "carcass",
                "box",
                (CAB_DEPTH, CAB_WIDTH, CAB_HEIGHT),
                tex,
                make_T((-CAB_DEPTH / 2, 0, CAB_HEIGHT / 2)),
            ),
        ),
    )


def drawer_body(name: str, label: str, seed: int) -> Body:
    front = Texture(
        (0.78, 0.75, 0.66),
        (0.52, 0.60, 0.70),
        seed=seed,
        scales=(0.025, 0.007, 0.0025),
        speckle=0.03,
    )
    tray = Texture((0.70, 0.62, 0.50), (0.85, 0.78, 0.65), seed=seed + 1, scales=(0.03, 0.008))
    metal = Texture(
        (0.45, 0.45, 0.48), (0.70, 0.70, 0.72), seed=seed + 2, scales=(0.01, 0.003), spots=0.0
    )
    rot = make_T(R=np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]))  # part z along body y
    handle = rot.copy()
    handle[:3, 3] = [HANDLE_X, 0, 0]
    return Body(
        name,
        label,
        (
            Part("front", "box", (FRONT_T, DRAWER_W, DRAWER_H), front, make_T((0, 0, 0))),
            Part(
                "tray",
                "box",
                (0.26, DRAWER_W - 0.03, DRAWER_H - 0.03),
                tray,
                make_T((-0.13 - FRONT_T / 2, 0, -0.005)),
            ),
            Part("handle", "cylinder", (0.008, 0.13), metal, handle),
            Part(
                "post_l",
                "box",
                (0.025, 0.01, 0.01),
                metal,
                make_T((FRONT_T / 2 + 0.0125, -0.055, 0)),
            ),
            Part(
                "post_r",
                "box",
                (0.025, 0.01, 0.01),
                metal,
                make_T((FRONT_T / 2 + 0.0125, 0.055, 0)),
            ),
        ),
    )


def fixture_pose(x: float, y: float, yaw: float) -> np.ndarray:
    """``T_world_fixture`` (4, 4): origin at world (x, y, 0) [m], yaw [rad] about z."""
    return make_T((x, y, 0.0), yaw=yaw)


def fixture_demo(
    S: Script, fps: float, phase: str, grasp: int, params: dict[str, float | int]
) -> Demo:
    """End a fixture demonstration (drawer, door) and package it as one ``phase``.

    The hand holds 0.4 s, releases, holds 0.6 s more; the body moves on its rails or
    hinge, so there is no tremor and no free hand in the flow.
    """
    S.hold(0.4)
    release = S.frame
    S.hold(0.6)
    T = S.result(tremor_m=0.0, tremor_rad=0.0)
    return Demo(
        fps=fps,
        T_world_body=T,
        T_world_hand=np.zeros_like(T),
        hand_present=np.zeros(len(T), bool),
        phases=[(phase, 0, len(T) - 1)],
        grasp_frame=grasp,
        release_frame=release,
        params=params,
    )


class DrawerMatching(Task):
    name = "drawer_matching"
    geometry = "full_6D_pose"
    fps = 20.0
    instruction = "Open the upper drawer to match the lower drawer."
    rationale = (
        "The upper drawer must end up aligned with the lower drawer: the lower drawer's "
        "full pose is the target; the pull follows the video relative to it, with the "
        "drawer's orientation tracked."
    )
    #: (fixture x, y, yaw, lower drawer extension [m])
    configs: ClassVar = [
        (0.60, 0.24, -1.45, 0.13),
        (0.57, 0.22, -1.30, 0.11),
        (0.63, 0.27, -1.60, 0.15),
        (0.54, 0.26, -1.40, 0.12),
        (0.64, 0.20, -1.50, 0.14),
        (0.60, 0.25, -1.20, 0.12),
    ]

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        """Cabinet at x 0.54..0.64, y 0.20..0.27, front yaw -1.60..-1.20 rad (facing -y,
        towards the robot's side), the lower drawer out 0.11..0.15 m."""
        lo, hi = [0.54, 0.20, -1.60, 0.11], [0.64, 0.27, -1.20, 0.15]
        return tuple(round(float(x), 4) for x in rng.uniform(lo, hi))

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        fx, fy, fyaw, ext = self.configs[variant]
        T_f = fixture_pose(fx, fy, fyaw)
        upper = drawer_body("upper_drawer", "upper drawer", 43)
        lower = drawer_body("lower_drawer", "lower drawer", 47)
        T_upper = T_f @ make_T((FRONT_T / 2, 0, UPPER_Z))
        T_lower = T_f @ make_T((FRONT_T / 2 + ext, 0, LOWER_Z))
        axis = T_f[:3, 0]
        return Layout(
            bodies=[table_body(), cabinet_body(), lower, upper],
            poses={
                "table": np.eye(4),
                "cabinet": T_f,
                "lower_drawer": T_lower,
                "upper_drawer": T_upper,
            },
            manipulated="upper_drawer",
            target="lower_drawer",
            instruction=self.instruction,
            target_geometry=TargetGeometry(pose=matrix_to_pose(T_lower)),
            cues=TargetCues(body="lower_drawer", label="lower drawer"),
            success={
                "slide_axis": [float(x) for x in axis],
                "lower_extension": float(ext),
                "upper_closed_position": [float(x) for x in T_upper[:3, 3]],
                "required_fraction": 2.0 / 3.0,
                "T_world_fixture": T_f.tolist(),
            },
        )

    def demo(
        self, layout: Layout, index: int, rng: np.random.Generator, *, tremor: float = 1.0
    ) -> Demo:
        T0 = layout.poses["upper_drawer"]
        axis = np.asarray(layout.success["slide_axis"])
        ext = layout.success["lower_extension"] * rng.uniform(0.95, 1.06)
        S = Script(T0, self.fps, rng)
        S.hold(1.0 + 0.1 * index)
        grasp = S.frame
        # people pull in one go or with a small hesitation
        if rng.random() < 0.5:
            mid = T0.copy()
            mid[:3, 3] += axis * ext * rng.uniform(0.45, 0.6)
            S.move(mid, 0.9, tremor=0.0)
            S.hold(0.15)
        end = T0.copy()
        end[:3, 3] += axis * ext
        S.move(end, 1.1, tremor=0.0)
        return fixture_demo(
            S, self.fps, "pull", grasp, {"index": index, "pulled_extension": float(ext)}
        )

    def phase_policies(self) -> list[PhasePolicy]:
        return [PhasePolicy("pull", MotionSource.retain_video, Reference.target, full_tracking())]

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        out = np.array([1.0, 0, 0])
        hx = HANDLE_X
        return [
            GraspSpec(
                "good",
                np.array([hx + 0.008, 0, 0]),
                Pointing.inward,
                np.array([[hx + 0.008, 0, 0.02], [hx + 0.008, 0, -0.02]]),
                T_tcp(np.array([hx, 0, 0]), -out, [0, 0, 1]),
                0.016,
                "the handle's middle, jaws closing vertically",
            ),
            GraspSpec(
                "ok",
                np.array([hx + 0.008, 0.035, 0]),
                Pointing.inward,
                np.array([[hx + 0.008, 0.035, 0.02], [hx + 0.008, 0.035, -0.02]]),
                T_tcp(np.array([hx, 0.035, 0]), -out, [0, 0, 1]),
                0.016,
                "the handle, off centre",
            ),
            GraspSpec(
                "poor",
                np.array([FRONT_T / 2, -0.1, -0.035]),
                Pointing.inward,
                "normal",
                T_tcp(np.array([FRONT_T / 2, -0.1, -0.035]), -out, [0, 0, 1]),
                0.0,
                "the flat front panel; the opening cue is parallel to the approach",
            ),
        ]


# ------------------------------------------------------------------------ microwave

MW_DEPTH, MW_WIDTH, MW_HEIGHT = 0.34, 0.46, 0.28
DOOR_W, DOOR_H, DOOR_T = 0.38, 0.26, 0.025
HINGE_Y = -MW_WIDTH / 2
#: door front to handle axis: 3.4 cm of clearance behind the 1.1 cm handle for the fingers
HANDLE_STANDOFF = 0.045


def microwave_body() -> Body:
    shell = Texture(
        (0.62, 0.63, 0.66), (0.80, 0.81, 0.83), seed=51, scales=(0.04, 0.01, 0.003), speckle=0.02
    )
    panel = Texture(
        (0.18, 0.20, 0.22), (0.55, 0.60, 0.62), seed=52, scales=(0.012, 0.004), spots=0.0
    )
    return Body(
        "microwave",
        "microwave",
        (
            Part(
                "shell",
                "box",
                (MW_DEPTH, MW_WIDTH, MW_HEIGHT),
                shell,
                make_T((-MW_DEPTH / 2, 0, MW_HEIGHT / 2)),
            ),
            Part(
                "panel",
                "box",
                (0.006, MW_WIDTH - DOOR_W - 0.01, MW_HEIGHT - 0.04),
                panel,
                make_T((0.003, HINGE_Y + DOOR_W + (MW_WIDTH - DOOR_W) / 2, MW_HEIGHT / 2)),
            ),
        ),
    )


def door_body() -> Body:
    """Door frame: origin on the hinge axis at the door's bottom, x outward, y along the door."""
    frame = Texture(
        (0.70, 0.71, 0.74), (0.88, 0.88, 0.90), seed=53, scales=(0.03, 0.008, 0.003), speckle=0.03
    )
    window = Texture(
        (0.22, 0.26, 0.28), (0.40, 0.46, 0.48), seed=54, scales=(0.02, 0.006, 0.002), spots=0.0
    )
    metal = Texture(
        (0.25, 0.25, 0.28), (0.50, 0.50, 0.54), seed=55, scales=(0.01, 0.003), spots=0.0
    )
    return Body(
        "door",
        "microwave door",
        (
            Part(
                "door",
                "box",
                (DOOR_T, DOOR_W, DOOR_H),
                frame,
                make_T((DOOR_T / 2, DOOR_W / 2, DOOR_H / 2)),
            ),
            Part(
                "window",
                "box",
                (0.004, DOOR_W * 0.62, DOOR_H * 0.66),
                window,
                make_T((DOOR_T + 0.002, DOOR_W * 0.42, DOOR_H / 2)),
            ),
            Part(
                "handle",
                "cylinder",
                (0.011, 0.17),
                metal,
                make_T((DOOR_T + HANDLE_STANDOFF, DOOR_W - 0.04, DOOR_H / 2)),
            ),
            Part(
                "post_t",
                "box",
                (HANDLE_STANDOFF, 0.012, 0.012),
                metal,
                make_T((DOOR_T + HANDLE_STANDOFF / 2, DOOR_W - 0.04, DOOR_H / 2 + 0.07)),
            ),
            Part(
                "post_b",
                "box",
                (HANDLE_STANDOFF, 0.012, 0.012),
                metal,
                make_T((DOOR_T + HANDLE_STANDOFF / 2, DOOR_W - 0.04, DOOR_H / 2 - 0.07)),
            ),
        ),
    )


def hinge_layout(
    instruction: str,
    fixture: Body,
    T_world_fixture: np.ndarray,
    hinged: Body,
    T_world_hinged: np.ndarray,
    *,
    cue_offset: tuple[float, float],
    cue_heights: tuple[float, ...],
    label: str,
) -> Layout:
    """The layout of a hinged part (door, lid) on its fixture, on the table.

    The hinge is the hinged body's z axis through its frame origin (world frame, metres);
    the axis cues are the points a VLM draws along the hinge line on the part's face next
    to the hinge edge: (x, y) = ``cue_offset`` in the hinged body's frame, z at each of
    ``cue_heights``. Opening swings the free edge outwards (negative angle about z)."""
    origin = T_world_hinged[:3, 3]
    direction = T_world_hinged[:3, 2]
    x, y = cue_offset
    along = np.array([T_world_hinged[:3, :3] @ [x, y, z] + origin for z in cue_heights])
    return Layout(
        bodies=[table_body(), fixture, hinged],
        poses={"table": np.eye(4), fixture.name: T_world_fixture, hinged.name: T_world_hinged},
        manipulated=hinged.name,
        target=fixture.name,
        instruction=instruction,
        target_geometry=TargetGeometry(
            origin=[float(v) for v in origin], direction=[float(v) for v in direction]
        ),
        cues=TargetCues(body=hinged.name, label=label, along=along, origin=along[0]),
        success={
            "hinge_origin": [float(v) for v in origin],
            "hinge_direction": [float(v) for v in direction],
            "opening_sign": -1.0,
            "required_fraction": 2.0 / 3.0,
            "T_world_fixture": T_world_fixture.tolist(),
            "T_world_door_closed": T_world_hinged.tolist(),
        },
    )


class MicrowaveOpening(Task):
    name = "microwave_opening"
    geometry = "axis"
    fps = 20.0
    instruction = "Open the microwave door."
    #: demonstrated opening angle range [deg]
    opening_deg: ClassVar[tuple[float, float]] = (70.0, 95.0)
    rationale = (
        "The door swings about its hinge: the hinge axis is the target; the opening "
        "follows the video relative to the axis with the door's orientation tracked."
    )
    #: (fixture x, y, yaw)
    configs: ClassVar = [
        (0.52, 0.24, -1.45),
        (0.50, 0.22, -1.30),
        (0.55, 0.27, -1.60),
        (0.47, 0.26, -1.40),
        (0.58, 0.22, -1.50),
        (0.53, 0.25, -1.20),
    ]

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        """Microwave at x 0.47..0.58, y 0.22..0.27, front yaw -1.60..-1.20 rad."""
        lo, hi = [0.47, 0.22, -1.60], [0.58, 0.27, -1.20]
        return tuple(round(float(x), 4) for x in rng.uniform(lo, hi))

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        fx, fy, fyaw = self.configs[variant]
        T_f = fixture_pose(fx, fy, fyaw)
        T_door = T_f @ make_T((0.0, HINGE_Y, 0.01))
        return hinge_layout(
            self.instruction,
            microwave_body(),
            T_f,
            door_body(),
            T_door,
            cue_offset=(DOOR_T, 0.007),
            cue_heights=(0.03, 0.09, 0.15, 0.21, 0.24),
            label="door hinge",
        )

    def demo(
        self, layout: Layout, index: int, rng: np.random.Generator, *, tremor: float = 1.0
    ) -> Demo:
        T0 = layout.poses[layout.manipulated]
        angle = np.deg2rad(rng.uniform(*self.opening_deg))
        S = Script(T0, self.fps, rng)
        S.hold(1.0 + 0.1 * index)
        grasp = S.frame
        n = S.frames_for(2.0, jitter=0.2)
        gamma = 1.0 + rng.uniform(-0.3, 0.3)
        theta = angle * min_jerk((np.arange(1, n + 1) / n) ** gamma)
        for th in theta:  # opening swings the free edge outwards: -theta about the hinge z
            S.poses.append(T0 @ make_T(yaw=-th))
            S.tremor.append(0.0)
        return fixture_demo(
            S, self.fps, "open", grasp, {"index": index, "opening_angle_rad": float(angle)}
        )

    def phase_policies(self) -> list[PhasePolicy]:
        return [PhasePolicy("open", MotionSource.retain_video, Reference.target, full_tracking())]

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        hx, hy, hz = DOOR_T + HANDLE_STANDOFF, DOOR_W - 0.04, DOOR_H / 2
        out = np.array([1.0, 0, 0])
        return [
            GraspSpec(
                "good",
                np.array([hx + 0.011, hy, hz]),
                Pointing.inward,
                np.array([[hx + 0.011, hy - 0.02, hz], [hx + 0.011, hy + 0.02, hz]]),
                T_tcp(np.array([hx, hy, hz]), -out, [0, 1, 0]),
                0.022,
                "the handle's middle, jaws closing across it",
            ),
            GraspSpec(
                "ok",
                np.array([hx + 0.011, hy, hz + 0.05]),
                Pointing.inward,
                np.array([[hx + 0.011, hy - 0.02, hz + 0.05], [hx + 0.011, hy + 0.02, hz + 0.05]]),
                T_tcp(np.array([hx, hy, hz + 0.05]), -out, [0, 1, 0]),
                0.022,
                "the handle, high",
            ),
            GraspSpec(
                "poor",
                np.array([DOOR_T + 0.004, 0.15, hz]),
                Pointing.inward,
                "normal",
                T_tcp(np.array([DOOR_T, 0.15, hz]), -out, [0, 1, 0]),
                0.0,
                "the flat window; the opening cue is parallel to the approach",
            ),
        ]
