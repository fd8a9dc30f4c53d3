"""Replay a compiled plan on the Panda in a browser (viser) — ``strep view OUT_DIR``.

Builds a viser scene from ``OUT_DIR/trajectory.npz``: the Panda's link meshes (the
example-robot-data STL meshes, placed by Pinocchio from ``q`` and the gripper opening),
the reference and achieved object paths, the object frame with the object's grounded
points riding in the gripper, the grasp frame and a time slider with play/pause; from
the deployment scene (``plan.json``'s ``scene.path``, or ``scene``): its RGB-D point
cloud in colour and the grounded target geometry of ``deployment.yaml``; with ``sim``
the simulated execution (``OUT_DIR/sim/sim.npz`` of ``strep sim``) as a second, blue
robot and object beside the plan. The camera starts where the deployment camera stood,
looking at the workspace. viser and trimesh are imported lazily (``strep --help`` stays
fast). World frame = ``panda_link0``, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from strep.errors import StrepInputError


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return (float(w), float(x), float(y), float(z))


def load_trajectory(out_dir: Path) -> dict[str, np.ndarray]:
    """The arrays of ``out_dir/trajectory.npz`` (exit 2 with a clear message otherwise)."""
    path = Path(out_dir) / "trajectory.npz"
    if not path.is_file():
        raise StrepInputError(f"{path}: missing (is {out_dir} the output of a feasible compile?)")
    from strep.fileio import read_npz

    arrays = read_npz(path, what="plan's trajectory.npz")
    for key in ("t", "q", "gripper", "object_reference", "object_achieved"):
        if key not in arrays:
            raise StrepInputError(f"{path}: no '{key}' array")
    return arrays


def scene_cloud(scene_dir: Path, *, stride: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) float32 and colours (N, 3) uint8 of the scene's valid depth."""
    from strep.scene import load_scene

    scene = load_scene(scene_dir)
    depth = scene.depth[::stride, ::stride]
    v, u = np.mgrid[0 : scene.depth.shape[0] : stride, 0 : scene.depth.shape[1] : stride]
    ok = np.isfinite(depth) & (depth > 0)
    uv = np.stack([u[ok], v[ok]], axis=-1).astype(float)
    points = scene.camera.pixels_to_world(uv, depth[ok])
    colours = scene.rgb[::stride, ::stride][ok]
    return points.astype(np.float32), np.asarray(colours, dtype=np.uint8)


def scene_dir_of(out_dir: Path) -> Path | None:
    """The deployment scene a compile output was made from (``plan.json``), if it still exists."""
    import json

    try:
        data = json.loads((Path(out_dir) / "plan.json").read_text(encoding="utf-8"))
        path = Path(data["scene"]["path"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return path if (path / "camera.yaml").is_file() else None


def load_sim(out_dir: Path) -> dict[str, np.ndarray]:
    """The arrays of ``out_dir/sim/sim.npz`` (exit 2 naming it when missing or unreadable)."""
    path = Path(out_dir) / "sim" / "sim.npz"
    if not path.is_file():
        raise StrepInputError(f"{path}: missing: run `strep sim {out_dir} CASE` first")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError) as exc:
        raise StrepInputError(f"{path}: cannot read: {exc}") from None
    for key in ("q", "finger", "body"):
        if key not in arrays:
            raise StrepInputError(f"{path}: no '{key}' array")
    return arrays


def _add_target(server: Any, target: Any) -> None:
    """The grounded target geometry (``TargetGeometry``) as markers, in green."""
    green = (40, 200, 90)
    if target.pose is not None:
        from strep.geometry.target import pose_to_matrix

        T = pose_to_matrix(target.pose)
        server.scene.add_frame(
            "/target/pose",
            wxyz=_wxyz(T[:3, :3]),
            position=tuple(T[:3, 3]),
            axes_length=0.1,
            axes_radius=0.005,
        )
    if target.point is not None:
        p = np.asarray(target.point, float)
        server.scene.add_icosphere("/target/point", radius=0.012, color=green, position=tuple(p))
        if target.normal is not None:
            n = np.asarray(target.normal, float)
            seg = np.array([[p, p + 0.12 * n]], dtype=np.float32)
            server.scene.add_line_segments(
                "/target/normal", points=seg, colors=green, thickness=4.0
            )
            a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
            a /= np.linalg.norm(a)
            b = np.cross(n, a)
            corners = [
                p + 0.12 * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))
            ]
            ring = np.array([[corners[i], corners[(i + 1) % 4]] for i in range(4)], np.float32)
            server.scene.add_line_segments(
                "/target/plane", points=ring, colors=green, thickness=2.0
            )
    if target.origin is not None and target.direction is not None:
        o = np.asarray(target.origin, float)
        d = np.asarray(target.direction, float)
        seg = np.array([[o - 0.05 * d, o + 0.35 * d]], dtype=np.float32)
        server.scene.add_line_segments("/target/axis", points=seg, colors=green, thickness=5.0)


def _add_robot(
    server: Any, prefix: str, visual: Any, mesh_dir: Path, colour: Any, opacity: float
) -> list[tuple[int, Any]]:
    import trimesh

    handles: list[tuple[int, Any]] = []
    for gid, g in enumerate(visual.geometryObjects):
        stl = mesh_dir / (Path(g.meshPath).stem + ".stl")
        if not stl.is_file():
            continue
        mesh: Any = trimesh.load(stl, force="mesh")
        mesh.apply_scale(np.asarray(g.meshScale, dtype=float))
        h = server.scene.add_mesh_simple(
            f"{prefix}/{g.name}",
            vertices=np.asarray(mesh.vertices, dtype=np.float32),
            faces=np.asarray(mesh.faces, dtype=np.uint32),
            color=colour if "finger" not in g.name else (60, 60, 60),
            opacity=opacity,
        )
        handles.append((gid, h))
    return handles


@dataclass
class PlanViewer:
    """A running viser scene of one plan; :meth:`show` moves it to a sample index."""

    server: Any
    traj: dict[str, np.ndarray]
    _model: Any
    _data: Any
    _geoms: Any
    _gdata: Any
    _handles: list[tuple[int, Any]] = field(default_factory=list)
    _object: Any = None
    sim: dict[str, np.ndarray] | None = None
    _sim_handles: list[tuple[int, Any]] = field(default_factory=list)
    _sim_object: Any = None
    _sim_T_body_obj: np.ndarray | None = None

    @property
    def samples(self) -> int:
        return int(self.traj["t"].shape[0])

    def _place(self, handles: list[tuple[int, Any]], q7: np.ndarray, opening: float) -> None:
        import pinocchio as pin

        q = np.zeros(self._model.nq)
        q[:7] = q7
        q[7:9] = 0.5 * opening
        pin.forwardKinematics(self._model, self._data, q)
        pin.updateGeometryPlacements(self._model, self._data, self._geoms, self._gdata)
        for gid, handle in handles:
            M = self._gdata.oMg[gid]
            handle.position = tuple(float(x) for x in M.translation)
            handle.wxyz = _wxyz(np.asarray(M.rotation))

    def show(self, k: int) -> None:
        k = int(np.clip(k, 0, self.samples - 1))
        self._place(self._handles, self.traj["q"][k], float(self.traj["gripper"][k]))
        if self._object is not None:
            T = self.traj["object_achieved"][k]
            self._object.position = tuple(float(x) for x in T[:3, 3])
            self._object.wxyz = _wxyz(T[:3, :3])
        if self.sim is not None:
            j = min(k, self.sim["q"].shape[0] - 1)
            self._place(self._sim_handles, self.sim["q"][j], float(self.sim["finger"][j]))
            if self._sim_object is not None:
                T = self.sim["body"][j]
                if self._sim_T_body_obj is not None:
                    T = T @ self._sim_T_body_obj
                self._sim_object.position = tuple(float(x) for x in T[:3, 3])
                self._sim_object.wxyz = _wxyz(T[:3, :3])

    def stop(self) -> None:
        self.server.stop()


def _sim_T_body_obj(sim: dict[str, np.ndarray], traj: dict[str, np.ndarray]) -> np.ndarray:
    """T_body_obj of the simulated body: its first pose against the plan's object frame."""
    T_body0 = sim["body"][0]
    T_obj0 = traj["object_achieved"][0]
    return np.linalg.inv(T_body0) @ T_obj0


def build_viewer(
    out_dir: Path,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    scene: Path | None = None,
    sim: bool = False,
) -> PlanViewer:
    """Start a viser server on ``host:port`` and add the robot, scene, paths and frames."""
    import pinocchio as pin
    import viser

    from strep.optimize.robot import load_panda

    traj = load_trajectory(out_dir)
    sim_arrays = load_sim(out_dir) if sim else None
    scene_dir = scene if scene is not None else scene_dir_of(out_dir)
    if scene is not None and not (scene / "camera.yaml").is_file():
        raise StrepInputError(f"{scene}: not a scene directory (no camera.yaml)")
    panda = load_panda()
    model, _collision, visual = pin.buildModelsFromUrdf(
        str(panda.urdf_path), package_dirs=[str(panda.package_dir.parent.parent)]
    )
    data = model.createData()
    gdata = pin.GeometryData(visual)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        _add_stage(server, traj, scene_dir)
        mesh_dir = panda.package_dir / "panda_description" / "meshes" / "collision"
        handles = _add_robot(server, "/panda", visual, mesh_dir, (235, 235, 240), 1.0)
        _add_paths(server, traj, sim_arrays)
        obj, has_points = _add_object_frames(server, traj)
        viewer = PlanViewer(server, traj, model, data, visual, gdata, handles, obj)
        if sim_arrays is not None:
            _add_simulated(viewer, sim_arrays, visual, mesh_dir, has_points)
        viewer.show(0)
        return viewer
    except BaseException:
        server.stop()
        raise


def _add_stage(server: Any, traj: dict[str, np.ndarray], scene_dir: Path | None) -> None:
    """The table grid; with a scene, its point cloud and grounded target; the initial
    camera at the deployment camera (or a fixed eye) looking at the object's first pose."""
    server.scene.set_up_direction("+z")
    server.scene.add_grid("/table", width=1.6, height=1.6, position=(0.5, 0.0, 0.0), cell_size=0.1)
    look = traj["object_achieved"][0, :3, 3]
    eye = np.array([1.6, -0.8, 0.9])
    if scene_dir is not None:
        from strep.scene.io import load_camera
        from strep.skill import load_binding

        points, colours = scene_cloud(scene_dir)
        server.scene.add_point_cloud(
            "/scene/cloud", points=points, colors=colours, point_size=0.003
        )
        eye = load_camera(scene_dir / "camera.yaml").T_wc[:3, 3]
        if (scene_dir / "deployment.yaml").is_file():
            _add_target(server, load_binding(scene_dir).target)
    server.initial_camera.position = np.asarray(eye, dtype=float)
    server.initial_camera.look_at = np.asarray(look, dtype=float)
    server.initial_camera.up = (0.0, 0.0, 1.0)


def _add_paths(
    server: Any, traj: dict[str, np.ndarray], sim_arrays: dict[str, np.ndarray] | None
) -> None:
    """The object's reference and achieved paths (and the simulated one) as polylines."""
    ref = traj["object_reference"][:, :3, 3]
    ach = traj["object_achieved"][:, :3, 3]
    paths = [("reference", ref, (90, 90, 90)), ("achieved", ach, (200, 60, 60))]
    if sim_arrays is not None:
        T_bo = _sim_T_body_obj(sim_arrays, traj)
        paths.append(("simulated", (sim_arrays["body"] @ T_bo)[:, :3, 3], (40, 110, 230)))
    for name, pts, colour in paths:
        if pts.shape[0] >= 2:
            seg = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
            server.scene.add_line_segments(
                f"/paths/{name}", points=seg, colors=colour, thickness=2.0
            )


def _add_object_frames(server: Any, traj: dict[str, np.ndarray]) -> tuple[Any, bool]:
    """The grasp frame (when the plan has one) and the moving object frame with its
    grounded points; returns the object frame's handle and whether it has points."""
    if "grasp" in traj:
        G = traj["grasp"]
        server.scene.add_frame(
            "/grasp",
            wxyz=_wxyz(G[:3, :3]),
            position=tuple(G[:3, 3]),
            axes_length=0.06,
            axes_radius=0.003,
        )
    obj = server.scene.add_frame("/object", axes_length=0.08, axes_radius=0.004)
    has_points = "object_points" in traj and traj["object_points"].shape[0]
    if has_points:
        server.scene.add_point_cloud(
            "/object/points",
            points=traj["object_points"].astype(np.float32),
            colors=(255, 170, 0),
            point_size=0.004,
        )
    return obj, has_points


def _add_simulated(
    viewer: PlanViewer,
    sim_arrays: dict[str, np.ndarray],
    visual: Any,
    mesh_dir: Path,
    has_points: bool,
) -> None:
    """The simulated execution as a second, translucent blue robot and object frame."""
    server, traj = viewer.server, viewer.traj
    viewer.sim = sim_arrays
    viewer._sim_T_body_obj = _sim_T_body_obj(sim_arrays, traj)
    viewer._sim_handles = _add_robot(server, "/simulated", visual, mesh_dir, (120, 160, 255), 0.45)
    viewer._sim_object = server.scene.add_frame(
        "/simulated_object", axes_length=0.06, axes_radius=0.003
    )
    if has_points:
        server.scene.add_point_cloud(
            "/simulated_object/points",
            points=traj["object_points"].astype(np.float32),
            colors=(40, 110, 230),
            point_size=0.004,
        )


def serve(
    out_dir: Path,
    *,
    host: str,
    port: int,
    speed: float = 1.0,
    scene: Path | None = None,
    sim: bool = False,
    start_s: float = 0.0,
    paused: bool = False,
) -> None:
    """Serve the replay with a time slider and a play checkbox until interrupted.

    ``start_s``: the slider's initial time, s; ``paused``: start with play off (a still
    scene, e.g. for a screenshot).
    """
    import time

    viewer = build_viewer(out_dir, host=host, port=port, scene=scene, sim=sim)
    t = viewer.traj["t"]
    slider = viewer.server.gui.add_slider(
        "time [s]",
        min=0.0,
        max=float(t[-1]),
        step=float(t[1] - t[0]),
        initial_value=float(np.clip(start_s, 0.0, t[-1])),
    )
    playing = viewer.server.gui.add_checkbox("play", initial_value=not paused)
    label = viewer.server.gui.add_text("phase", initial_value="", disabled=True)
    phase = viewer.traj.get("phase")
    dt = float(t[1] - t[0]) if t.shape[0] > 1 else 0.01
    try:
        k = round(slider.value / dt)
        shown = -1
        while True:
            if playing.value:
                k = (k + 1) % viewer.samples
                slider.value = float(t[k])
            else:
                k = round(slider.value / dt)
            if k != shown:
                viewer.show(k)
                shown = k
            if phase is not None:
                label.value = str(int(phase[min(k, phase.shape[0] - 1)]))
            time.sleep(dt / max(speed, 1e-3))
    finally:
        viewer.stop()
