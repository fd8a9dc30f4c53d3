"""Table-top tasks: apple placement, bottle placement, bar tapping, table wiping.

Each has a small free object on the table (z = 0) and a target on the table: a plate,
a wooden plate (board) or a drawn mark. The demonstration is what a person does:
the hand reaches in while the object rests, then grasp, lift, transport, the task
motion (descend and place / taps / wiping strokes), release, and the hand withdraws.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from strep.geometry.se3 import project_to_SO3
from strep.skill.models import TargetGeometry
from strep.vocab import MotionSource, Pointing, Reference
from strep.world.bodies import Body, Part, make_T
from strep.world.motion import Script
from strep.world.tasks.base import (
    WOOD,
    Demo,
    GraspSpec,
    Layout,
    PhasePolicy,
    SurfaceCue,
    T_tcp,
    TargetCues,
    Task,
    facing,
    free,
    table_body,
    upright,
)
from strep.world.texture import Mark, Texture

UP = np.array([0.0, 0.0, 1.0])
DOWN = -UP

# ------------------------------------------------------------------------ bodies


def apple_body() -> Body:
    skin = Texture(
        (0.62, 0.06, 0.05), (0.90, 0.55, 0.18), seed=21, scales=(0.02, 0.006, 0.002), speckle=0.03
    )
    stem = Texture((0.25, 0.16, 0.08), (0.35, 0.24, 0.12), seed=22, spots=0.0)
    return Body(
        "apple",
        "apple",
        (
            Part("flesh", "sphere", (0.038,), skin),
            Part("stem", "cylinder", (0.0035, 0.016), stem, make_T((0, 0, 0.042))),
        ),
    )


def lemon_body() -> Body:
    skin = Texture(
        (0.88, 0.76, 0.10), (0.98, 0.92, 0.35), seed=23, scales=(0.015, 0.005, 0.002), speckle=0.04
    )
    return Body("lemon", "lemon", (Part("peel", "ellipsoid", (0.042, 0.03, 0.03), skin),))


def plate_body() -> Body:
    tex = Texture(
        (0.90, 0.91, 0.93), (0.22, 0.36, 0.70), seed=24, scales=(0.025, 0.008, 0.003), contrast=0.8
    )
    return Body(
        "plate", "plate", (Part("dish", "cylinder", (0.11, 0.014), tex, make_T((0, 0, -0.007))),)
    )


def bottle_body() -> Body:
    glass = Texture((0.10, 0.45, 0.25), (0.55, 0.80, 0.60), seed=25, scales=(0.02, 0.006, 0.002))
    label = Texture((0.92, 0.90, 0.80), (0.75, 0.20, 0.15), seed=26, scales=(0.012, 0.004, 0.0015))
    cap = Texture((0.70, 0.12, 0.10), (0.90, 0.30, 0.20), seed=27, scales=(0.01, 0.003))
    return Body(
        "bottle",
        "bottle",
        (
            Part("body", "cylinder", (0.033, 0.07), glass, make_T((0, 0, 0.035))),
            Part("label", "cylinder", (0.0335, 0.08), label, make_T((0, 0, 0.11))),
            Part("neck", "cylinder", (0.016, 0.045), glass, make_T((0, 0, 0.1725))),
            Part("cap", "cylinder", (0.018, 0.02), cap, make_T((0, 0, 0.205))),
        ),
    )


BOTTLE_HEIGHT = 0.215
BAR_HEIGHT = 0.20
BAR_WIDTH = 0.032


def bar_body() -> Body:
    tex = Texture(
        (0.85, 0.45, 0.10), (0.98, 0.80, 0.40), seed=28, scales=(0.015, 0.005, 0.002), speckle=0.05
    )
    return Body(
        "bar",
        "bar",
        (
            Part(
                "bar",
                "box",
                (BAR_WIDTH, BAR_WIDTH, BAR_HEIGHT),
                tex,
                make_T((0, 0, BAR_HEIGHT / 2)),
            ),
        ),
    )


def board_body() -> Body:
    return Body(
        "board",
        "wooden plate",
        (Part("board", "box", (0.22, 0.18, 0.02), WOOD, make_T((0, 0, -0.01))),),
    )


SPONGE = (0.095, 0.062, 0.035)


def sponge_body() -> Body:
    foam = Texture(
        (0.95, 0.80, 0.15), (0.85, 0.60, 0.05), seed=29, scales=(0.01, 0.004, 0.0015), speckle=0.08
    )
    scrub = Texture((0.10, 0.50, 0.20), (0.25, 0.70, 0.35), seed=30, scales=(0.008, 0.003))
    sx, sy, sz = SPONGE
    return Body(
        "sponge",
        "sponge",
        (
            Part("scrub", "box", (sx, sy, 0.01), scrub, make_T((0, 0, 0.005))),
            Part("foam", "box", (sx, sy, sz - 0.01), foam, make_T((0, 0, 0.01 + (sz - 0.01) / 2))),
        ),
    )


# ------------------------------------------------------------------------ base class


def _rz(T: np.ndarray, yaw: float) -> np.ndarray:
    return T @ make_T(yaw=yaw)


class TabletopTask(Task):
    """Pick a free object, carry it to a target on the table, and do the task motion."""

    object_name: ClassVar[str]
    target_name: ClassVar[str]
    #: (object x, y, yaw, target x, y, yaw) for variant 0 (source) and 1..5 (deployment)
    configs: ClassVar[list[tuple[float, ...]]]
    xy_slots: ClassVar[tuple[int, ...]] = (0, 3)
    #: height of the object frame origin above its contact face
    rest_height: ClassVar[float] = 0.0
    target_height: ClassVar[float] = 0.0
    target_radius: ClassVar[float] = 0.08

    #: sampled layouts: object and target centres this far apart at least [m]
    min_separation: ClassVar[float] = 0.22

    def object_body(self) -> Body:
        raise NotImplementedError

    def target_body(self) -> Body:
        raise NotImplementedError

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        """Object at x 0.38..0.62, |y| <= 0.26, the target at x 0.40..0.64, |y| <= 0.22
        (the Panda's comfortable reach), any yaws, ``min_separation`` apart."""
        for _ in range(1000):
            o = rng.uniform([0.38, -0.26], [0.62, 0.26])
            t = rng.uniform([0.40, -0.22], [0.64, 0.22])
            if np.linalg.norm(o - t) >= self.min_separation:
                break
        yaw_o, yaw_t = rng.uniform(-np.pi, np.pi, 2)
        return tuple(round(float(x), 4) for x in (o[0], o[1], yaw_o, t[0], t[1], yaw_t))

    def check_config(self, variant: int) -> tuple[float, ...]:
        return self.configs[variant]

    def base_layout(self, variant: int, instruction: str) -> Layout:
        ox, oy, oyaw, tx, ty, tyaw = self.configs[variant]
        obj, tgt = self.object_body(), self.target_body()
        poses = {
            "table": np.eye(4),
            obj.name: make_T((ox, oy, self.rest_height), yaw=oyaw),
            tgt.name: make_T((tx, ty, self.target_height), yaw=tyaw),
        }
        p = np.array([tx, ty, self.target_height])
        return Layout(
            bodies=[table_body(), tgt, obj],
            poses=poses,
            manipulated=obj.name,
            target=tgt.name,
            instruction=instruction,
            target_geometry=self.target_model(p),
            cues=TargetCues(
                body=tgt.name,
                label=tgt.label,
                point=p,
                surface=SurfaceCue(tgt.name, p, UP, self.target_radius),
            ),
            success=self.success_params(p, variant),
        )

    def target_model(self, p: np.ndarray) -> TargetGeometry:
        if self.geometry == "point":
            return TargetGeometry(point=[float(x) for x in p])
        return TargetGeometry(point=[float(x) for x in p], normal=[0.0, 0.0, 1.0])

    def success_params(self, p: np.ndarray, variant: int) -> dict:
        return {"target_center": [float(x) for x in p], "target_radius": self.target_radius}

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        return self.base_layout(variant, self.instruction)

    # ------------------------------------------------------------------ demonstration

    def place_pose(
        self, layout: Layout, T0: np.ndarray, rng: np.random.Generator, yaw: float
    ) -> np.ndarray:
        p = np.asarray(layout.target_geometry.point)
        off = rng.uniform(-0.012, 0.012, 2)
        T = _rz(make_T((0, 0, 0), R=T0[:3, :3]), yaw)
        T[:3, 3] = [p[0] + off[0], p[1] + off[1], p[2] + self.rest_height]
        return T

    def carry(
        self,
        S: Script,
        layout: Layout,
        T_place: np.ndarray,
        rng: np.random.Generator,
        *,
        hover: float,
        tilt: float,
    ) -> None:
        """Lift, then carry (with a slight tilt half way) to ``hover`` above ``T_place``."""
        T0 = S.current
        lift = rng.uniform(0.09, 0.14)
        T_lift = T0.copy()
        T_lift[2, 3] += lift
        S.move(T_lift, 0.7, tremor=1.0)
        T_above = T_place.copy()
        T_above[2, 3] += hover
        T_mid = T_lift.copy()
        T_mid[:3, 3] = 0.5 * (T_lift[:3, 3] + T_above[:3, 3])
        T_mid[2, 3] = max(T_lift[2, 3], T_above[2, 3]) + rng.uniform(0.01, 0.04)
        ax = rng.normal(size=2)
        ax /= np.linalg.norm(ax)
        from scipy.spatial.transform import Rotation

        R_tilt = Rotation.from_rotvec(np.array([ax[0], ax[1], 0.0]) * tilt).as_matrix()
        T_mid[:3, :3] = R_tilt @ (0.5 * (T_lift[:3, :3] + T_above[:3, :3]))
        T_mid[:3, :3] = project_to_SO3(T_mid[:3, :3])
        S.move(T_mid, 0.7, tremor=1.0)
        S.move(T_above, 0.7, tremor=1.0)

    def task_motion(
        self, S: Script, layout: Layout, T_place: np.ndarray, rng: np.random.Generator, params: dict
    ) -> int:
        """Descend and place; returns the last frame of the transition phase."""
        k = S.frame
        S.move(T_place, 0.9, tremor=0.4)
        return k

    def demo(
        self, layout: Layout, index: int, rng: np.random.Generator, *, tremor: float = 1.0
    ) -> Demo:
        T0 = layout.poses[layout.manipulated].copy()
        S = Script(T0, self.fps, rng)
        S.hold(0.9 + 0.1 * index)  # the hand reaches in; the object rests
        grasp = S.frame
        yaw = rng.uniform(-0.5, 0.5)
        T_place = self.place_pose(layout, T0, rng, yaw)
        params: dict = {"index": index}
        self.carry(
            S,
            layout,
            T_place,
            rng,
            hover=rng.uniform(0.05, 0.08),
            tilt=self.carry_tilt * rng.uniform(0.5, 1.0),
        )
        k = self.task_motion(S, layout, T_place, rng, params)
        S.hold(0.35)
        release = S.frame
        S.hold(0.6)
        T = S.result(tremor_m=0.0015 * tremor, tremor_rad=0.008 * tremor)
        params["place_position"] = [float(x) for x in T[release, :3, 3]]
        phase_names = [p.name for p in self.phase_policies()]
        return Demo(
            fps=self.fps,
            T_world_body=T,
            T_world_hand=np.zeros_like(T),
            hand_present=np.zeros(len(T), bool),
            phases=[(phase_names[0], 0, k), (phase_names[1], k + 1, len(T) - 1)],
            grasp_frame=grasp,
            release_frame=release,
            params=params,
        )

    carry_tilt: ClassVar[float] = 0.12


# ------------------------------------------------------------------------ the tasks


class ApplePlacement(TabletopTask):
    name = "apple_placement"
    geometry = "point"
    fps = 20.0
    instruction = "Place the apple on the plate."
    reuses = ("lemon",)
    object_name = "apple"
    target_name = "plate"
    rest_height = 0.038
    target_height = 0.014
    target_radius = 0.09
    carry_tilt = 0.5
    rationale = (
        "Only where the apple ends up matters: a point on the plate; its orientation "
        "is irrelevant. The reach and lift is a transition; the placement follows the "
        "video relative to the plate."
    )
    configs: ClassVar = [
        (0.45, -0.15, 0.0, 0.56, 0.12, 0.0),
        (0.40, -0.22, 0.6, 0.60, 0.05, 0.3),
        (0.52, -0.05, -0.4, 0.45, 0.20, -0.2),
        (0.60, -0.18, 1.2, 0.42, 0.08, 0.5),
        (0.38, 0.10, 2.0, 0.62, -0.10, 0.0),
        (0.48, 0.22, -1.0, 0.55, -0.06, 0.8),
    ]

    def object_body(self) -> Body:
        return apple_body()

    def target_body(self) -> Body:
        return plate_body()

    def success_params(self, p: np.ndarray, variant: int) -> dict:
        return {"plate_center": [float(x) for x in p], "plate_radius": 0.11}

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        if reuse == "lemon" and deploy:
            lay = self.base_layout(variant, "Place the lemon on the plate.")
            lemon = lemon_body()
            ax, ay = lay.poses["apple"][:2, 3]
            # the lemon lies where the apple was; the apple moves aside as a distractor
            lay.poses["lemon"] = make_T((ax, ay, 0.03), yaw=0.7)
            shift = np.array([0.0, 0.12 if ay < 0.05 else -0.12])
            lay.poses["apple"] = make_T((ax + 0.06, ay + shift[1], 0.038), yaw=0.3)
            lay.bodies.append(lemon)
            lay.manipulated = "lemon"
            lay.distractors = ["apple"]
            return lay
        return self.base_layout(variant, self.instruction)

    def phase_policies(self) -> list[PhasePolicy]:
        return [
            PhasePolicy("transport", MotionSource.transition),
            PhasePolicy("place", MotionSource.retain_video, Reference.target, free()),
        ]

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        r = 0.038 if layout.manipulated == "apple" else 0.03
        c, side = facing(layout, toward_camera)
        top = np.array([0, 0, r])
        low = r * (0.7 * c + np.array([0, 0, -0.7]))
        return [
            GraspSpec(
                "good",
                top,
                Pointing.down,
                np.array([[0, -0.025, 0.02], [0, 0.025, 0.02]]),
                T_tcp(np.zeros(3), DOWN, [0, 1, 0]),
                2 * r,
                "top-down, across the fruit",
            ),
            GraspSpec(
                "ok",
                np.array([0.012, 0.01, r * 0.96]),
                Pointing.down,
                np.array([[-0.025, 0, 0.02], [0.025, 0, 0.02]]),
                T_tcp(np.array([0.012, 0.01, 0.0]), DOWN, [1, 0, 0]),
                2 * r,
                "top-down, off centre",
            ),
            GraspSpec(
                "poor",
                low,
                Pointing.inward,
                "normal",
                T_tcp(np.array([0, 0, -r * 0.7]), -low, side),
                2 * r,
                "low on the side near the table; opening along the approach",
            ),
        ]


class BottlePlacement(TabletopTask):
    name = "bottle_placement"
    geometry = "point_normal"
    fps = 20.0
    instruction = "Place the bottle upright on the plate."
    reuses = ("relaxed",)
    object_name = "bottle"
    target_name = "plate"
    rest_height = 0.0
    target_height = 0.014
    target_radius = 0.09
    rationale = (
        "The bottle must stand upright on the plate: a point and the plate's normal. "
        "Reaching the plate is a transition; the placement follows the video relative "
        "to the plate with the bottle's up axis aligned to the normal."
    )
    configs: ClassVar = [
        (0.45, -0.15, 0.0, 0.58, 0.12, 0.0),
        (0.40, -0.24, 0.8, 0.62, 0.04, 0.2),
        (0.55, -0.08, -0.6, 0.44, 0.20, 0.0),
        (0.62, -0.20, 1.5, 0.45, 0.06, -0.4),
        (0.40, 0.12, -1.2, 0.63, -0.12, 0.5),
        (0.50, 0.22, 2.4, 0.52, -0.05, 1.0),
    ]

    def object_body(self) -> Body:
        return bottle_body()

    def target_body(self) -> Body:
        return plate_body()

    def success_params(self, p: np.ndarray, variant: int) -> dict:
        return {
            "plate_center": [float(x) for x in p],
            "plate_radius": 0.11,
            "upright_axis_body": [0.0, 0.0, 1.0],
            "max_tilt_rad": 0.26,
        }

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        if reuse == "relaxed" and deploy:
            lay = self.base_layout(
                variant, "Place the bottle on the plate; it does not need to stay upright."
            )
            lay.success["upright_required"] = False
            return lay
        lay = self.base_layout(variant, self.instruction)
        lay.success["upright_required"] = True
        return lay

    def phase_policies(self) -> list[PhasePolicy]:
        return [
            PhasePolicy("approach", MotionSource.transition),
            PhasePolicy("place", MotionSource.retain_video, Reference.target, upright("target")),
        ]

    def deploy_policies(self, reuse: str | None) -> list[PhasePolicy]:
        if reuse == "relaxed":
            return [
                PhasePolicy("approach", MotionSource.transition),
                PhasePolicy("place", MotionSource.retain_video, Reference.target, free()),
            ]
        return self.phase_policies()

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        h, r, z = BOTTLE_HEIGHT, 0.0335, 0.11
        c, side = facing(layout, toward_camera)
        centre = np.array([0, 0, z])
        return [
            GraspSpec(
                "good",
                np.array([0, 0, h]),
                Pointing.down,
                np.array([[0, -0.017, h - 0.005], [0, 0.017, h - 0.005]]),
                T_tcp(np.array([0, 0, h - 0.012]), DOWN, [0, 1, 0]),
                0.036,
                "top-down on the cap, across it",
            ),
            GraspSpec(
                "ok",
                centre + r * c,
                Pointing.inward,
                np.array([centre + 0.95 * r * side, centre - 0.95 * r * side]),
                T_tcp(centre, -c, side),
                0.066,
                "from the side around the label, across its silhouette",
            ),
            GraspSpec(
                "poor",
                np.array([0.025, 0.0, 0.15]),
                Pointing.down,
                "normal",
                T_tcp(np.array([0.025, 0, 0.15]), DOWN, [0, 1, 0]),
                0.066,
                "on the shoulder; the surface normal is parallel to the approach",
            ),
        ]


class BarTapping(TabletopTask):
    name = "bar_tapping"
    geometry = "point_normal"
    fps = 20.0
    instruction = "Tap the bar on the wooden plate a few times, then stand it upright on it."
    object_name = "bar"
    target_name = "board"
    rest_height = 0.0
    target_height = 0.02
    target_radius = 0.08
    carry_tilt = 0.08
    rationale = (
        "The taps hit the wooden plate's surface with the bar upright: a point and the "
        "surface normal. The approach is a transition; the taps follow the video relative "
        "to the plate with the bar's up axis aligned to its normal."
    )
    configs: ClassVar = [
        (0.45, -0.18, 0.0, 0.58, 0.10, 0.0),
        (0.40, -0.25, 0.7, 0.62, 0.02, 0.4),
        (0.55, -0.10, -0.5, 0.46, 0.18, -0.3),
        (0.62, -0.20, 1.2, 0.44, 0.05, 0.6),
        (0.40, 0.14, -0.9, 0.62, -0.12, -0.5),
        (0.50, 0.22, 2.0, 0.54, -0.06, 1.1),
    ]

    def object_body(self) -> Body:
        return bar_body()

    def target_body(self) -> Body:
        return board_body()

    def success_params(self, p: np.ndarray, variant: int) -> dict:
        return {
            "board_center": [float(x) for x in p],
            "board_size": [0.22, 0.18],
            "board_yaw": float(self.configs[variant][5]),
            "tip_body": [0.0, 0.0, 0.0],
            "tap_tolerance": 0.01,
            "upright_axis_body": [0.0, 0.0, 1.0],
            "max_tilt_rad": 0.26,
        }

    def phase_policies(self) -> list[PhasePolicy]:
        return [
            PhasePolicy("approach", MotionSource.transition),
            PhasePolicy("tap", MotionSource.retain_video, Reference.target, upright("target")),
        ]

    def task_motion(
        self, S: Script, layout: Layout, T_place: np.ndarray, rng: np.random.Generator, params: dict
    ) -> int:
        k = S.frame
        n_taps = int(rng.integers(3, 6))
        freq = rng.uniform(2.0, 3.0)
        taps = []
        for _ in range(n_taps):
            down = T_place.copy()
            down[2, 3] += rng.uniform(0.0, 0.004)
            S.move(down, 0.5 / freq, tremor=0.0, jitter=0.1, skew=0.1)
            taps.append(S.frame)
            up = T_place.copy()
            up[2, 3] += rng.uniform(0.03, 0.05)
            up[:2, 3] += rng.normal(0, 0.003, 2)
            S.move(up, 0.5 / freq, tremor=0.3, jitter=0.1, skew=0.1)
        S.move(T_place, 0.5, tremor=0.0)
        params.update(n_taps=n_taps, tap_hz=float(freq), tap_frames=taps)
        return k

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        h, w = BAR_HEIGHT, BAR_WIDTH / 2
        c, _ = facing(layout, toward_camera)
        faces = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
        n = faces[int(np.argmax(faces @ c))]  # the side face the camera sees best
        across = np.cross([0.0, 0.0, 1.0], n)

        def side(height: float) -> np.ndarray:
            return np.array([0, 0, height]) + w * n

        return [
            GraspSpec(
                "good",
                np.array([0, 0, h]),
                Pointing.down,
                np.array([[0, -w, h - 0.005], [0, w, h - 0.005]]),
                T_tcp(np.array([0, 0, h - 0.015]), DOWN, [0, 1, 0]),
                BAR_WIDTH,
                "top-down on the upper end, across it",
            ),
            GraspSpec(
                "ok",
                side(0.14),
                Pointing.inward,
                np.array([side(0.14) - 0.9 * w * across, side(0.14) + 0.9 * w * across]),
                T_tcp(np.array([0, 0, 0.14]), -n, across),
                BAR_WIDTH,
                "from the side, high",
            ),
            GraspSpec(
                "poor",
                side(0.04),
                Pointing.inward,
                "normal",
                T_tcp(np.array([0, 0, 0.04]), -n, across),
                BAR_WIDTH,
                "low on the side; the opening cue is parallel to the approach",
            ),
        ]


#: the second mark lies this far from the board centre: about 5 cm clear of its edge
MARK_BESIDE_BOARD = 0.20


def _board_spot(sponge: np.ndarray, mark: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Board centre and second-mark centre (xy) for the second_mark reuse: both clear of the
    sponge and the first mark, which stays clearly farther from the board (best of a grid;
    the second mark reachable at x 0.38..0.66, |y| < 0.26)."""
    from strep.world.render import default_camera

    camera = default_camera()
    corners = np.array([[sx_, sy_] for sx_ in (-0.13, 0.13) for sy_ in (-0.13, 0.13)])
    best = (np.zeros(2), np.zeros(2))
    best_score = -float("inf")
    for x in np.linspace(0.36, 0.84, 13):
        for y in np.linspace(-0.36, 0.36, 19):
            board = np.array([x, y])
            uv = camera.project_world(np.c_[board + corners, np.full(4, 0.02)])
            if not (uv.min(0) > 10).all() or not (uv.max(0) < [630, 470]).all():
                continue  # the board in full view
            for phi in np.linspace(0, 2 * np.pi, 12, endpoint=False):
                m2 = board + MARK_BESIDE_BOARD * np.array([np.cos(phi), np.sin(phi)])
                if not (0.38 <= m2[0] <= 0.66 and abs(m2[1]) < 0.26):
                    continue
                terms = [
                    np.linalg.norm(m2 - sponge) - 0.12,
                    np.linalg.norm(m2 - mark) - 0.12,
                    # unambiguous: the first mark is clearly farther from the board
                    np.linalg.norm(board - mark) - (MARK_BESIDE_BOARD + 0.10),
                    np.linalg.norm(board - sponge) - 0.20,
                ]
                score = float(np.min(terms))
                if score > best_score:
                    best, best_score = (board, m2), score
    return best


class TableWiping(TabletopTask):
    name = "table_wiping"
    geometry = "plane"
    fps = 15.0
    instruction = "Wipe the mark off the table with the sponge."
    reuses: ClassVar[tuple[str, ...]] = ("second_mark",)
    object_name = "sponge"
    target_name = "table"
    rest_height = 0.0
    target_radius = 0.08
    carry_tilt = 0.06
    rationale = (
        "Wiping slides the sponge over the table around the mark: the table plane. "
        "Reaching the mark is a transition; the strokes follow the video within the "
        "plane, the sponge's bottom kept parallel to the table."
    )
    #: (sponge x, y, yaw, mark x, y, mark angle seed)
    configs: ClassVar = [
        (0.42, -0.20, 0.0, 0.60, 0.10, 0.0),
        (0.38, -0.26, 0.6, 0.64, 0.02, 1.0),
        (0.55, -0.12, -0.5, 0.45, 0.18, 2.0),
        (0.62, -0.22, 1.1, 0.46, 0.05, 3.0),
        (0.40, 0.15, -1.0, 0.64, -0.10, 4.0),
        (0.50, 0.24, 2.1, 0.54, -0.08, 5.0),
    ]

    def object_body(self) -> Body:
        return sponge_body()

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        sx, sy, syaw, mx, my, _ = super().sample_config(rng)
        return (sx, sy, syaw, mx, my, float(rng.integers(0, 50)))

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        sx, sy, syaw, mx, my, mseed = self.configs[variant]
        marks = [Mark((mx, my), 0.04, seed=int(mseed) + 1)]
        bodies_extra: list[Body] = []
        poses = {"table": np.eye(4), "sponge": make_T((sx, sy, 0.0), yaw=syaw)}
        instruction = self.instruction
        selected = 0
        if reuse == "second_mark" and deploy:
            # a second mark next to a wooden board; the instruction selects that one
            (bx, by), m2 = _board_spot(np.array([sx, sy]), np.array([mx, my]))
            marks.append(Mark((float(m2[0]), float(m2[1])), 0.035, seed=int(mseed) + 11))
            board = board_body()
            bodies_extra.append(board)
            poses["board"] = make_T((float(bx), float(by), 0.02), yaw=0.3)
            instruction = "Wipe the mark next to the wooden plate with the sponge."
            selected = 1
        table = table_body(tuple(marks))
        m = marks[selected]
        p = np.array([m.center[0], m.center[1], 0.0])
        lay = Layout(
            bodies=[table, *bodies_extra, sponge_body()],
            poses=poses,
            manipulated="sponge",
            target="table",
            instruction=instruction,
            target_geometry=TargetGeometry(point=[float(x) for x in p], normal=[0.0, 0.0, 1.0]),
            cues=TargetCues(
                body="table",
                label="mark on the table",
                point=p,
                surface=SurfaceCue("table", p, UP, 0.07),
            ),
            success={
                "plane_point": [float(x) for x in p],
                "plane_normal": [0.0, 0.0, 1.0],
                "marks": [
                    {
                        "center": [float(mk.center[0]), float(mk.center[1]), 0.0],
                        "radius": mk.radius,
                        "seed": mk.seed,
                        "polyline": [[float(a), float(b)] for a, b in mk.polyline()],
                    }
                    for mk in marks
                ],
                "selected_mark": selected,
                "stroke_width": 0.012,
                "sponge_footprint": [SPONGE[0], SPONGE[1]],
            },
            distractors=[b.name for b in bodies_extra],
        )
        return lay

    def plane_frame(self, layout: Layout) -> np.ndarray:
        """``T_world_plane`` of the wiped surface: origin at the target point, z its normal
        (the table: world axes)."""
        T = np.eye(4)
        T[:3, 3] = np.asarray(layout.target_geometry.point, float)
        return T

    def place_pose(
        self, layout: Layout, T0: np.ndarray, rng: np.random.Generator, yaw: float
    ) -> np.ndarray:
        P = self.plane_frame(layout)
        T = _rz(make_T((0, 0, 0), R=T0[:3, :3]), 0.5 * yaw)
        T[:3, :3] = P[:3, :3] @ T[:3, :3]
        local = np.array([rng.uniform(-0.03, 0.0), rng.uniform(-0.03, 0.0), 0.0])
        T[:3, 3] = P[:3, :3] @ local + P[:3, 3]
        return T

    def task_motion(
        self, S: Script, layout: Layout, T_place: np.ndarray, rng: np.random.Generator, params: dict
    ) -> int:
        """Strokes in the plane (its frame from :meth:`plane_frame`), in contact."""
        P = self.plane_frame(layout)
        S.move(T_place, 0.7, tremor=0.3)
        k = S.frame  # contact: the approach ends, the wiping starts
        angle = rng.uniform(0, np.pi)
        d = np.array([np.cos(angle), np.sin(angle), 0.0])
        amp = rng.uniform(0.045, 0.065)
        n = int(rng.integers(2, 4))
        for i in range(2 * n):
            T = S.current.copy()
            side = 1.0 if i % 2 == 0 else -1.0
            lateral = np.array([-d[1], d[0], 0.0]) * rng.uniform(-0.012, 0.012)
            T[:3, 3] = P[:3, :3] @ (side * amp * d + lateral) + P[:3, 3]
            S.move(T, 0.38, tremor=0.0, jitter=0.2)
        T = S.current.copy()
        T[:3, 3] = P[:3, :3] @ (rng.uniform(-0.01, 0.01, 3) * [1, 1, 0]) + P[:3, 3]
        S.move(T, 0.4, tremor=0.0)
        params.update(
            strokes=n,
            stroke_direction=[float(x) for x in P[:3, :3] @ d],
            stroke_amplitude=float(amp),
        )
        return k

    def phase_policies(self) -> list[PhasePolicy]:
        return [
            PhasePolicy("approach", MotionSource.transition),
            PhasePolicy("wipe", MotionSource.retain_video, Reference.target, upright("target")),
        ]

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        sx, sy, sz = SPONGE
        return [
            GraspSpec(
                "good",
                np.array([0, 0, sz]),
                Pointing.down,
                np.array([[0, -sy / 2, sz - 0.01], [0, sy / 2, sz - 0.01]]),
                T_tcp(np.array([0, 0, sz - 0.015]), DOWN, [0, 1, 0]),
                sy,
                "top-down across the short side",
            ),
            GraspSpec(
                "ok",
                np.array([0.02, 0.005, sz]),
                Pointing.down,
                np.array([[0.02, -sy / 2, sz - 0.01], [0.02, sy / 2, sz - 0.01]]),
                T_tcp(np.array([0.02, 0.005, sz - 0.015]), DOWN, [0, 1, 0]),
                sy,
                "top-down, off centre",
            ),
            GraspSpec(
                "poor",
                np.array([-0.01, 0, sz]),
                Pointing.down,
                np.array([[-sx / 2, 0, sz - 0.01], [sx / 2, 0, sz - 0.01]]),
                T_tcp(np.array([-0.01, 0, sz - 0.015]), DOWN, [1, 0, 0]),
                sx,
                "across the long side: wider than the jaws",
            ),
        ]
