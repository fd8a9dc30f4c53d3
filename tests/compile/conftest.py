"""Registers the compile end-to-end fixtures (defined in ``compile_support``)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from compile_support import compiled, deploy_scenes, skills, world_dir

__all__ = ["compiled", "deploy_scenes", "skills", "world_dir"]
