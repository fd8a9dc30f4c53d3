"""Replay a compiled plan on the Panda in a browser (viser) — ``strep view OUT_DIR``.

Builds a viser scene from ``OUT_DIR/trajectory.npz``: the Panda's link meshes (the
example-robot-data STL meshes, placed by Pinocchio from ``q`` and the gripper opening),
the reference and achieved object paths, the object frame, the grasp frame and a time
slider with play/pause. viser and trimesh are imported lazily (``strep --help`` stays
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

    @property
    def samples(self) -> int:
        return int(self.traj["t"].shape[0])

    def show(self, k: int) -> None:
        import pinocchio as pin

        k = int(np.clip(k, 0, self.samples - 1))
        q = np.zeros(self._model.nq)
        q[:7] = self.traj["q"][k]
        half = 0.5 * float(self.traj["gripper"][k])
        q[7:9] = half
        pin.forwardKinematics(self._model, self._data, q)
        pin.updateGeometryPlacements(self._model, self._data, self._geoms, self._gdata)
        for gid, handle in self._handles:
            M = self._gdata.oMg[gid]
            handle.position = tuple(float(x) for x in M.translation)
            handle.wxyz = _wxyz(np.asarray(M.rotation))
        if self._object is not None:
            T = self.traj["object_achieved"][k]
            self._object.position = tuple(float(x) for x in T[:3, 3])
            self._object.wxyz = _wxyz(T[:3, :3])

    def stop(self) -> None:
        self.server.stop()


def build_viewer(out_dir: Path, *, host: str = "127.0.0.1", port: int = 8080) -> PlanViewer:
    """Start a viser server on ``host:port`` and add the robot, paths and frames."""
    import pinocchio as pin
    import trimesh
    import viser

    from strep.optimize.robot import load_panda

    traj = load_trajectory(out_dir)
    panda = load_panda()
    model, _collision, visual = pin.buildModelsFromUrdf(
        str(panda.urdf_path), package_dirs=[str(panda.package_dir.parent.parent)]
    )
    data = model.createData()
    gdata = pin.GeometryData(visual)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        server.scene.add_grid("/table", width=2.0, height=2.0, position=(0.5, 0.0, 0.0))
        mesh_dir = panda.package_dir / "panda_description" / "meshes" / "collision"
        handles: list[tuple[int, Any]] = []
        for gid, g in enumerate(visual.geometryObjects):
            stl = mesh_dir / (Path(g.meshPath).stem + ".stl")
            if not stl.is_file():
                continue
            mesh: Any = trimesh.load(stl, force="mesh")
            mesh.apply_scale(np.asarray(g.meshScale, dtype=float))
            h = server.scene.add_mesh_simple(
                f"/panda/{g.name}",
                vertices=np.asarray(mesh.vertices, dtype=np.float32),
                faces=np.asarray(mesh.faces, dtype=np.uint32),
                color=(235, 235, 240) if "finger" not in g.name else (60, 60, 60),
            )
            handles.append((gid, h))
        ref = traj["object_reference"][:, :3, 3]
        ach = traj["object_achieved"][:, :3, 3]
        for name, pts, colour in (
            ("reference", ref, (90, 90, 90)),
            ("achieved", ach, (200, 60, 60)),
        ):
            if pts.shape[0] >= 2:
                seg = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
                server.scene.add_line_segments(
                    f"/paths/{name}", points=seg, colors=colour, thickness=2.0
                )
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
        if "object_points" in traj and traj["object_points"].shape[0]:
            server.scene.add_point_cloud(
                "/object/points",
                points=traj["object_points"].astype(np.float32),
                colors=(255, 170, 0),
                point_size=0.004,
            )
        viewer = PlanViewer(server, traj, model, data, visual, gdata, handles, obj)
        viewer.show(0)
        return viewer
    except BaseException:
        server.stop()
        raise


def serve(out_dir: Path, *, host: str, port: int, speed: float = 1.0) -> None:
    """Serve the replay with a time slider and a play checkbox until interrupted."""
    import time

    viewer = build_viewer(out_dir, host=host, port=port)
    t = viewer.traj["t"]
    slider = viewer.server.gui.add_slider(
        "time [s]", min=0.0, max=float(t[-1]), step=float(t[1] - t[0]), initial_value=0.0
    )
    playing = viewer.server.gui.add_checkbox("play", initial_value=True)
    label = viewer.server.gui.add_text("phase", initial_value="", disabled=True)
    phase = viewer.traj.get("phase")
    dt = float(t[1] - t[0]) if t.shape[0] > 1 else 0.01
    try:
        k = 0
        while True:
            if playing.value:
                k = (k + 1) % viewer.samples
                slider.value = float(t[k])
            else:
                k = round(slider.value / dt)
            viewer.show(k)
            if phase is not None:
                label.value = str(int(phase[min(k, phase.shape[0] - 1)]))
            time.sleep(dt / max(speed, 1e-3))
    finally:
        viewer.stop()
