"""Scene directories (SPEC section 3): one RGB-D observation with its camera."""

from strep.scene.camera import Camera
from strep.scene.io import Scene, SceneError, load_scene, write_scene

__all__ = ["Camera", "Scene", "SceneError", "load_scene", "write_scene"]
