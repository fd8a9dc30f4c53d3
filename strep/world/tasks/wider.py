"""Tasks of the wider world: one or more per geometry, unlike the paper's six.

They are made by the same task classes and code paths as the paper's tasks (layouts,
scripted demonstrations, oracle cues and grasps), only with other shapes, other
orientations of the mechanism, and supports that are raised or tilted:

- ``block_on_stand`` (point): a wooden cube put on a raised stand 12 cm above the table;
- ``tin_on_ramp`` (point_normal): a tin stood flat on a board sloping 10-17 deg;
- ``lid_opening`` (axis): a chest lid about a horizontal hinge, lifted 55-75 deg;
- ``board_wiping`` (plane): a mark wiped off a raised board sloping 9-16 deg;
- ``box_stacking`` (full_6D_pose): a tea box stacked on a crate, edges aligned.

World frame = Panda base, table top z = 0, metres, radians.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from strep.geometry.target import matrix_to_pose
from strep.skill.models import TargetGeometry
from strep.vocab import MotionSource, Pointing, Reference
from strep.world.bodies import Body, Part, make_T
from strep.world.tasks.articulated import MicrowaveOpening, fixture_pose, hinge_layout
from strep.world.tasks.base import (
    WOOD,
    GraspSpec,
    Layout,
    PhasePolicy,
    SurfaceCue,
    T_tcp,
    TargetCues,
    facing,
    free,
    full_tracking,
    table_body,
    upright,
)
from strep.world.tasks.tabletop import DOWN, UP, TabletopTask, TableWiping, _rz
from strep.world.texture import Mark, Texture


def tilted(position: np.ndarray | tuple, yaw: float, tilt: float) -> np.ndarray:
    """``T_world_body`` at ``position``: yaw about world z, then tilt about the body x."""
    R = Rotation.from_euler("zx", [yaw, tilt]).as_matrix()
    return make_T(np.asarray(position, float), R=R)


def stand_body(name: str, size: tuple[float, float, float], seed: int) -> Body:
    """An upright block standing on the table (origin at its bottom centre)."""
    tex = Texture((0.30, 0.32, 0.36), (0.50, 0.52, 0.56), seed=seed, scales=(0.04, 0.01, 0.004))
    return Body(
        name,
        name.replace("_", " "),
        (Part("block", "box", size, tex, make_T((0, 0, size[2] / 2))),),
    )


def _top_grasps(
    top: float, across: float, along: float, *, poor_long: bool, note: str
) -> list[GraspSpec]:
    """Good / ok top-down grasps across a box top at height ``top`` (``across`` the body y
    extent, ``along`` the x extent); the poor one across the long side or ``normal``."""
    good = GraspSpec(
        "good",
        np.array([0, 0, top]),
        Pointing.down,
        np.array([[0, -across / 2, top - 0.01], [0, across / 2, top - 0.01]]),
        T_tcp(np.array([0, 0, top - 0.015]), DOWN, [0, 1, 0]),
        across,
        f"top-down across the {note}",
    )
    ok = GraspSpec(
        "ok",
        np.array([0.015, 0.004, top]),
        Pointing.down,
        np.array([[0.015, -across / 2, top - 0.01], [0.015, across / 2, top - 0.01]]),
        T_tcp(np.array([0.015, 0.004, top - 0.015]), DOWN, [0, 1, 0]),
        across,
        "top-down, off centre",
    )
    if poor_long:
        poor = GraspSpec(
            "poor",
            np.array([-0.01, 0, top]),
            Pointing.down,
            np.array([[-along / 2, 0, top - 0.01], [along / 2, 0, top - 0.01]]),
            T_tcp(np.array([-0.01, 0, top - 0.015]), DOWN, [1, 0, 0]),
            along,
            "across the long side: wider than the jaws",
        )
    else:
        poor = GraspSpec(
            "poor",
            np.array([0.01, 0.0, top]),
            Pointing.down,
            "normal",
            T_tcp(np.array([0.01, 0, top - 0.015]), DOWN, [0, 1, 0]),
            across,
            "on the top face; the opening cue is parallel to the approach",
        )
    return [good, ok, poor]


# ------------------------------------------------------------------ point: raised stand

BLOCK = 0.05
STAND = (0.14, 0.14, 0.12)


def block_body() -> Body:
    return Body(
        "block",
        "wooden block",
        (Part("cube", "box", (BLOCK, BLOCK, BLOCK), WOOD, make_T((0, 0, BLOCK / 2))),),
    )


def raised_stand_body() -> Body:
    tex = Texture(
        (0.20, 0.42, 0.60), (0.80, 0.86, 0.90), seed=61, scales=(0.03, 0.008, 0.003), speckle=0.03
    )
    return Body(
        "stand",
        "stand",
        (Part("column", "box", STAND, tex, make_T((0, 0, -STAND[2] / 2))),),
    )


class BlockOnStand(TabletopTask):
    """Point target on a support raised 12 cm above the table."""

    name = "block_on_stand"
    geometry = "point"
    fps = 20.0
    instruction = "Put the wooden block on the raised stand."
    object_name = "block"
    target_name = "stand"
    rest_height = 0.0
    target_height = STAND[2]
    target_radius = 0.05
    carry_tilt = 0.3
    rationale = (
        "Only where the block ends up matters: a point on the stand's top; its "
        "orientation is irrelevant. The reach and lift is a transition; the placement "
        "follows the video relative to the stand."
    )
    configs: ClassVar = [
        (0.45, -0.16, 0.3, 0.56, 0.12, 0.2),
        (0.40, -0.22, 0.9, 0.60, 0.06, -0.3),
        (0.54, -0.06, -0.5, 0.44, 0.20, 0.6),
        (0.60, -0.18, 1.3, 0.43, 0.06, 0.0),
        (0.40, 0.12, 2.1, 0.62, -0.10, 0.4),
        (0.50, 0.22, -1.1, 0.54, -0.08, -0.7),
    ]

    def object_body(self) -> Body:
        return block_body()

    def target_body(self) -> Body:
        return raised_stand_body()

    def success_params(self, p: np.ndarray, variant: int) -> dict:
        return {"plate_center": [float(x) for x in p], "plate_radius": self.target_radius}

    def phase_policies(self) -> list[PhasePolicy]:
        return [
            PhasePolicy("transport", MotionSource.transition),
            PhasePolicy("place", MotionSource.retain_video, Reference.target, free()),
        ]

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        return _top_grasps(BLOCK, BLOCK, BLOCK, poor_long=False, note="cube")


# ------------------------------------------------------------------ point_normal: ramp

TIN_R, TIN_H = 0.034, 0.075
RAMP = (0.22, 0.18, 0.02)
RAMP_HEIGHT = 0.075


def tin_body() -> Body:
    metal = Texture((0.55, 0.56, 0.60), (0.80, 0.80, 0.84), seed=62, scales=(0.01, 0.003))
    label = Texture((0.85, 0.20, 0.12), (0.95, 0.85, 0.30), seed=63, scales=(0.012, 0.004, 0.0015))
    return Body(
        "tin",
        "tin",
        (
            Part(
                "can", "cylinder", (TIN_R, TIN_H - 0.01), label, make_T((0, 0, (TIN_H - 0.01) / 2))
            ),
            Part("lid", "cylinder", (TIN_R - 0.002, 0.01), metal, make_T((0, 0, TIN_H - 0.005))),
        ),
    )


def ramp_body() -> Body:
    """A board whose top face is the body's z = 0 plane (tilted by its pose)."""
    return Body(
        "ramp", "sloped board", (Part("board", "box", RAMP, WOOD, make_T((0, 0, -RAMP[2] / 2))),)
    )


class TinOnRamp(TabletopTask):
    """point_normal on a tilted support: the tin's axis goes to the board's normal."""

    name = "tin_on_ramp"
    geometry = "point_normal"
    fps = 20.0
    instruction = "Stand the tin flat on the sloped board."
    object_name = "tin"
    target_name = "ramp"
    rest_height = 0.0
    target_radius = 0.07
    carry_tilt = 0.1
    rationale = (
        "The tin must stand flat on the sloped board: a point and the board's normal. "
        "Reaching the board is a transition; the placement follows the video relative to "
        "the board with the tin's axis aligned to the board's normal."
    )
    #: (tin x, y, yaw, board x, y, yaw, tilt about the board's x [rad])
    configs: ClassVar = [
        (0.45, -0.16, 0.0, 0.57, 0.12, 0.3, 0.24),
        (0.40, -0.24, 0.7, 0.60, 0.04, 0.0, 0.20),
        (0.55, -0.08, -0.5, 0.45, 0.18, 0.6, 0.28),
        (0.62, -0.20, 1.4, 0.46, 0.05, -0.4, 0.18),
        (0.40, 0.12, -1.1, 0.62, -0.12, 1.0, 0.26),
        (0.50, 0.22, 2.3, 0.52, -0.05, -0.8, 0.22),
    ]

    def object_body(self) -> Body:
        return tin_body()

    def target_body(self) -> Body:
        return ramp_body()

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        base = super().sample_config(rng)
        return (*base, round(float(rng.uniform(0.17, 0.30)), 4))

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        ox, oy, oyaw, tx, ty, tyaw, tilt = self.configs[variant]
        T_ramp = tilted((tx, ty, RAMP_HEIGHT), tyaw, tilt)
        stand = stand_body("ramp_stand", (0.07, 0.07, RAMP_HEIGHT - 0.03), 64)
        p, n = T_ramp[:3, 3].copy(), T_ramp[:3, 2].copy()
        return Layout(
            bodies=[table_body(), stand, ramp_body(), tin_body()],
            poses={
                "table": np.eye(4),
                "ramp_stand": make_T((tx, ty, 0.0), yaw=tyaw),
                "ramp": T_ramp,
                "tin": make_T((ox, oy, 0.0), yaw=oyaw),
            },
            manipulated="tin",
            target="ramp",
            instruction=self.instruction,
            target_geometry=TargetGeometry(
                point=[float(x) for x in p], normal=[float(x) for x in n]
            ),
            cues=TargetCues(
                body="ramp",
                label="sloped board",
                point=p,
                surface=SurfaceCue("ramp", p, n, self.target_radius),
            ),
            success={
                "support_frame": T_ramp.tolist(),
                "support_size": [RAMP[0], RAMP[1]],
                "target_radius": self.target_radius,
                "upright_axis_body": [0.0, 0.0, 1.0],
                "max_tilt_rad": 0.26,
            },
        )

    def place_pose(
        self, layout: Layout, T0: np.ndarray, rng: np.random.Generator, yaw: float
    ) -> np.ndarray:
        """Flat on the board: the table-frame rotation carried into the board's frame."""
        T_ramp = layout.poses["ramp"]
        R_tilt = T_ramp[:3, :3] @ layout.poses["ramp_stand"][:3, :3].T  # world z -> normal
        T = _rz(make_T((0, 0, 0), R=T0[:3, :3]), yaw)
        T[:3, :3] = R_tilt @ T[:3, :3]
        off = np.array([*rng.uniform(-0.012, 0.012, 2), 0.0])
        T[:3, 3] = T_ramp[:3, :3] @ off + T_ramp[:3, 3]
        return T

    def phase_policies(self) -> list[PhasePolicy]:
        return [
            PhasePolicy("approach", MotionSource.transition),
            PhasePolicy("place", MotionSource.retain_video, Reference.target, upright("target")),
        ]

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        c, side = facing(layout, toward_camera)
        z = 0.04
        centre = np.array([0, 0, z])
        return [
            GraspSpec(
                "good",
                np.array([0, 0, TIN_H]),
                Pointing.down,
                np.array([[0, -TIN_R * 0.9, TIN_H - 0.005], [0, TIN_R * 0.9, TIN_H - 0.005]]),
                T_tcp(np.array([0, 0, TIN_H - 0.015]), DOWN, [0, 1, 0]),
                2 * TIN_R,
                "top-down on the lid, across it",
            ),
            GraspSpec(
                "ok",
                centre + TIN_R * c,
                Pointing.inward,
                np.array([centre + 0.95 * TIN_R * side, centre - 0.95 * TIN_R * side]),
                T_tcp(centre, -c, side),
                2 * TIN_R,
                "from the side around the label, across its silhouette",
            ),
            GraspSpec(
                "poor",
                np.array([0.015, 0.0, TIN_H]),
                Pointing.down,
                "normal",
                T_tcp(np.array([0.015, 0, TIN_H - 0.015]), DOWN, [0, 1, 0]),
                2 * TIN_R,
                "on the lid; the opening cue is parallel to the approach",
            ),
        ]


# ------------------------------------------------------------------ axis: horizontal hinge

CHEST_D, CHEST_W, CHEST_H = 0.26, 0.36, 0.13
LID_T = 0.02
LID_HANDLE_STANDOFF = 0.04
#: lid frame in the chest frame: x up (outward when closed), y to the front, z along the
#: hinge (the chest's y), origin on the hinge line at the lid's end
R_CHEST_LID = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def chest_body() -> Body:
    tex = Texture((0.30, 0.40, 0.25), (0.55, 0.65, 0.45), seed=65, scales=(0.04, 0.01, 0.004))
    return Body(
        "chest",
        "chest",
        (
            Part(
                "box",
                "box",
                (CHEST_D, CHEST_W, CHEST_H),
                tex,
                make_T((-CHEST_D / 2, 0, CHEST_H / 2)),
            ),
        ),
    )


def lid_body() -> Body:
    """Lid frame: origin on the hinge line at one end, x outward (up when closed), y from
    the hinge towards the front edge, z along the hinge."""
    wood = Texture(
        (0.60, 0.45, 0.28), (0.85, 0.70, 0.50), seed=66, scales=(0.03, 0.008, 0.003), speckle=0.03
    )
    metal = Texture(
        (0.25, 0.25, 0.28), (0.50, 0.50, 0.54), seed=67, scales=(0.01, 0.003), spots=0.0
    )
    hx, hy, hz = LID_T + LID_HANDLE_STANDOFF, CHEST_D - 0.035, CHEST_W / 2
    return Body(
        "lid",
        "chest lid",
        (
            Part(
                "lid",
                "box",
                (LID_T, CHEST_D, CHEST_W),
                wood,
                make_T((LID_T / 2, CHEST_D / 2, CHEST_W / 2)),
            ),
            Part("handle", "cylinder", (0.01, 0.15), metal, make_T((hx, hy, hz))),
            Part(
                "post_a",
                "box",
                (LID_HANDLE_STANDOFF, 0.012, 0.012),
                metal,
                make_T((LID_T + LID_HANDLE_STANDOFF / 2, hy, hz + 0.065)),
            ),
            Part(
                "post_b",
                "box",
                (LID_HANDLE_STANDOFF, 0.012, 0.012),
                metal,
                make_T((LID_T + LID_HANDLE_STANDOFF / 2, hy, hz - 0.065)),
            ),
        ),
    )


class LidOpening(MicrowaveOpening):
    """axis target with a horizontal hinge: the lid swings up about the chest's back edge."""

    name = "lid_opening"
    geometry = "axis"
    fps = 20.0
    instruction = "Open the lid of the chest."
    opening_deg = (55.0, 75.0)
    rationale = (
        "The lid swings about its hinge along the chest's back edge: the hinge axis is "
        "the target; the opening follows the video relative to the axis with the lid's "
        "orientation tracked."
    )
    #: (chest front x, y, yaw): the front faces away from the robot, the hinge nearest it
    configs: ClassVar = [
        (0.66, 0.02, 0.0),
        (0.64, -0.10, 0.25),
        (0.68, 0.10, -0.2),
        (0.65, 0.14, 0.1),
        (0.67, -0.14, -0.3),
        (0.63, 0.0, 0.3),
    ]

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        """Chest front at x 0.63..0.69, |y| <= 0.15, yaw -0.35..0.35 rad."""
        lo, hi = [0.63, -0.15, -0.35], [0.69, 0.15, 0.35]
        return tuple(round(float(x), 4) for x in rng.uniform(lo, hi))

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        fx, fy, fyaw = self.configs[variant]
        T_f = fixture_pose(fx, fy, fyaw)
        T_lid = T_f @ make_T((-CHEST_D, -CHEST_W / 2, CHEST_H), R=R_CHEST_LID)
        return hinge_layout(
            self.instruction,
            chest_body(),
            T_f,
            lid_body(),
            T_lid,
            cue_offset=(LID_T, 0.007),
            cue_heights=(0.03, 0.1, 0.18, 0.26, 0.33),
            label="lid hinge",
        )

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        hx, hy, hz = LID_T + LID_HANDLE_STANDOFF, CHEST_D - 0.035, CHEST_W / 2
        out = np.array([1.0, 0, 0])  # the lid's outward normal: up while it is closed
        # the handle lies on top of the closed lid: a person (or VLM) points down at it
        return [
            GraspSpec(
                "good",
                np.array([hx + 0.01, hy, hz]),
                Pointing.down,
                np.array([[hx + 0.01, hy - 0.02, hz], [hx + 0.01, hy + 0.02, hz]]),
                T_tcp(np.array([hx, hy, hz]), -out, [0, 1, 0]),
                0.02,
                "the handle's middle, jaws closing across it",
            ),
            GraspSpec(
                "ok",
                np.array([hx + 0.01, hy, hz + 0.04]),
                Pointing.down,
                np.array([[hx + 0.01, hy - 0.02, hz + 0.04], [hx + 0.01, hy + 0.02, hz + 0.04]]),
                T_tcp(np.array([hx, hy, hz + 0.04]), -out, [0, 1, 0]),
                0.02,
                "the handle, off centre",
            ),
            GraspSpec(
                "poor",
                np.array([LID_T, 0.12, hz - 0.09]),
                Pointing.down,
                "normal",
                T_tcp(np.array([LID_T, 0.12, hz - 0.09]), -out, [0, 1, 0]),
                0.0,
                "the flat lid; the opening cue is parallel to the approach",
            ),
        ]


# ------------------------------------------------------------------ plane: sloped board

BOARD = (0.34, 0.26, 0.02)
BOARD_HEIGHT = 0.09


def wipe_board_body(mark: Mark) -> Body:
    tex = Texture(
        (0.86, 0.87, 0.84),
        (0.70, 0.74, 0.78),
        seed=68,
        scales=(0.05, 0.012, 0.004),
        spots=0.0,
        speckle=0.02,
        marks=(mark,),
    )
    return Body(
        "wipe_board",
        "sloped board",
        (Part("board", "box", BOARD, tex, make_T((0, 0, -BOARD[2] / 2))),),
    )


class BoardWiping(TableWiping):
    """plane target that is raised and tilted: the strokes follow the board's plane."""

    name = "board_wiping"
    geometry = "plane"
    fps = 15.0
    instruction = "Wipe the mark off the sloped board with the sponge."
    reuses: ClassVar[tuple[str, ...]] = ()
    target_name = "wipe_board"
    rationale = (
        "Wiping slides the sponge over the sloped board around the mark: the board's "
        "plane. Reaching the mark is a transition; the strokes follow the video within "
        "the plane, the sponge's bottom kept parallel to the board."
    )
    #: (sponge x, y, yaw, board x, y, mark seed, board yaw, tilt about its x [rad])
    configs: ClassVar = [
        (0.42, -0.20, 0.0, 0.58, 0.10, 0.0, 0.2, 0.22),
        (0.38, -0.26, 0.6, 0.60, 0.04, 1.0, -0.2, 0.18),
        (0.55, -0.14, -0.5, 0.46, 0.16, 2.0, 0.5, 0.26),
        (0.62, -0.22, 1.1, 0.48, 0.06, 3.0, 0.0, 0.16),
        (0.40, 0.16, -1.0, 0.60, -0.10, 4.0, -0.6, 0.24),
        (0.50, 0.24, 2.1, 0.55, -0.08, 5.0, 0.9, 0.20),
    ]

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        base = super().sample_config(rng)
        return (
            *base,
            round(float(rng.uniform(-np.pi, np.pi)), 4),
            round(float(rng.uniform(0.16, 0.28)), 4),
        )

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        sx, sy, syaw, bx, by, mseed, byaw, tilt = self.configs[variant]
        off = np.random.default_rng(int(mseed)).uniform(-0.03, 0.03, 2)
        mark = Mark((float(off[0]), float(off[1])), 0.04, seed=int(mseed) + 1)
        T_board = tilted((bx, by, BOARD_HEIGHT), byaw, tilt)
        T_plane = T_board @ make_T((off[0], off[1], 0.0))
        p, n = T_plane[:3, 3].copy(), T_plane[:3, 2].copy()
        stand = stand_body("board_stand", (0.10, 0.10, BOARD_HEIGHT - 0.04), 69)
        from strep.world.tasks.tabletop import SPONGE, sponge_body

        return Layout(
            bodies=[table_body(), stand, wipe_board_body(mark), sponge_body()],
            poses={
                "table": np.eye(4),
                "board_stand": make_T((bx, by, 0.0), yaw=byaw),
                "wipe_board": T_board,
                "sponge": make_T((sx, sy, 0.0), yaw=syaw),
            },
            manipulated="sponge",
            target="wipe_board",
            instruction=self.instruction,
            target_geometry=TargetGeometry(
                point=[float(x) for x in p], normal=[float(x) for x in n]
            ),
            cues=TargetCues(
                body="wipe_board",
                label="mark on the sloped board",
                point=p,
                surface=SurfaceCue("wipe_board", p, n, 0.07),
            ),
            success={
                "plane_point": [float(x) for x in p],
                "plane_normal": [float(x) for x in n],
                "plane_frame": T_board.tolist(),
                "plane_size": [BOARD[0], BOARD[1]],
                "marks": [
                    {
                        "center": [float(mark.center[0]), float(mark.center[1]), 0.0],
                        "radius": mark.radius,
                        "seed": mark.seed,
                        "polyline": [[float(a), float(b)] for a, b in mark.polyline()],
                        "frame": "plane_frame",
                    }
                ],
                "selected_mark": 0,
                "stroke_width": 0.012,
                "sponge_footprint": [SPONGE[0], SPONGE[1]],
            },
        )

    def plane_frame(self, layout: Layout) -> np.ndarray:
        """At the mark, rotated by the board's tilt only (world z -> the board's normal), so
        the sponge keeps its heading on the table when it is put on the board."""
        T = np.eye(4)
        T[:3, :3] = layout.poses["wipe_board"][:3, :3] @ layout.poses["board_stand"][:3, :3].T
        T[:3, 3] = np.asarray(layout.target_geometry.point, float)
        return T


# ------------------------------------------------------------------ full_6D_pose: stacking

TEA = (0.12, 0.065, 0.05)
CRATE = (0.18, 0.13, 0.09)


def tea_box_body() -> Body:
    tex = Texture(
        (0.15, 0.35, 0.25), (0.85, 0.75, 0.35), seed=70, scales=(0.015, 0.005, 0.002), speckle=0.04
    )
    return Body("tea_box", "tea box", (Part("box", "box", TEA, tex, make_T((0, 0, TEA[2] / 2))),))


def crate_body() -> Body:
    tex = Texture(
        (0.45, 0.22, 0.12), (0.85, 0.60, 0.35), seed=71, scales=(0.025, 0.007, 0.0025), speckle=0.03
    )
    return Body(
        "crate", "crate", (Part("crate", "box", CRATE, tex, make_T((0, 0, -CRATE[2] / 2))),)
    )


class BoxStacking(TabletopTask):
    """full_6D_pose of a free object: the box's pose relative to the crate's matters."""

    name = "box_stacking"
    geometry = "full_6D_pose"
    fps = 20.0
    instruction = "Stack the tea box on the crate, edges aligned."
    object_name = "tea_box"
    target_name = "crate"
    rest_height = 0.0
    target_height = CRATE[2]
    target_radius = 0.015
    carry_tilt = 0.12
    min_separation = 0.25
    rationale = (
        "The tea box must end on the crate with its edges aligned to the crate's: the "
        "crate's full pose is the target; the transport is a transition, the stacking "
        "follows the video relative to the crate with the box's orientation tracked."
    )
    configs: ClassVar = [
        (0.44, -0.17, 0.4, 0.57, 0.12, 0.2),
        (0.40, -0.23, 1.0, 0.61, 0.06, -0.4),
        (0.55, -0.08, -0.6, 0.45, 0.20, 0.7),
        (0.62, -0.20, 1.5, 0.45, 0.07, -0.1),
        (0.40, 0.14, -1.2, 0.62, -0.11, 0.5),
        (0.50, 0.23, 2.4, 0.53, -0.07, 1.2),
    ]

    def object_body(self) -> Body:
        return tea_box_body()

    def target_body(self) -> Body:
        return crate_body()

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        ox, oy, oyaw, tx, ty, tyaw = self.configs[variant]
        T_crate = make_T((tx, ty, CRATE[2]), yaw=tyaw)
        p = T_crate[:3, 3].copy()
        return Layout(
            bodies=[table_body(), crate_body(), tea_box_body()],
            poses={
                "table": np.eye(4),
                "crate": T_crate,
                "tea_box": make_T((ox, oy, 0.0), yaw=oyaw),
            },
            manipulated="tea_box",
            target="crate",
            instruction=self.instruction,
            target_geometry=TargetGeometry(pose=matrix_to_pose(T_crate)),
            cues=TargetCues(body="crate", label="crate", point=p),
            success={
                "support_frame": T_crate.tolist(),
                "support_size": [CRATE[0], CRATE[1]],
                "target_radius": 0.015,
                "max_yaw_error_rad": float(np.deg2rad(8.0)),
                "yaw_symmetry": 2,
                "upright_axis_body": [0.0, 0.0, 1.0],
                "max_tilt_rad": float(np.deg2rad(8.0)),
            },
        )

    def place_pose(
        self, layout: Layout, T0: np.ndarray, rng: np.random.Generator, yaw: float
    ) -> np.ndarray:
        """On the crate's top centre, edges aligned (the nearer of the two aligned yaws)."""
        T_crate = layout.poses["crate"]
        yc = float(np.arctan2(T_crate[1, 0], T_crate[0, 0]))
        y0 = float(np.arctan2(T0[1, 0], T0[0, 0]))
        turn = (yc - y0 + np.pi / 2) % np.pi - np.pi / 2  # to the nearer aligned yaw
        T = make_T(yaw=y0 + turn + rng.normal(0.0, 0.02))
        off = np.array([*rng.uniform(-0.004, 0.004, 2), 0.0])
        T[:3, 3] = T_crate[:3, :3] @ off + T_crate[:3, 3]
        return T

    def phase_policies(self) -> list[PhasePolicy]:
        return [
            PhasePolicy("transport", MotionSource.transition),
            PhasePolicy("stack", MotionSource.retain_video, Reference.target, full_tracking()),
        ]

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        return _top_grasps(TEA[2], TEA[1], TEA[0], poor_long=True, note="short side")


__all__ = ["UP", "BlockOnStand", "BoardWiping", "BoxStacking", "LidOpening", "TinOnRamp"]
