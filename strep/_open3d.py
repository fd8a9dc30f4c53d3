"""Import open3d safely: its wheels link the system ``libusb-1.0``.

Where the system library is missing, the copy shipped by the ``libusb-package``
wheel is preloaded first so the import succeeds. Use ``from strep._open3d import o3d``
everywhere instead of ``import open3d``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from typing import Any


def _preload_libusb() -> None:
    if ctypes.util.find_library("usb-1.0") is not None:
        return
    try:
        import libusb_package

        path = libusb_package.get_library_path()
    except Exception:  # the wheel is optional where the system library exists
        return
    if path is not None:
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)


_preload_libusb()
import open3d as _o3d  # noqa: E402

o3d: Any = _o3d
