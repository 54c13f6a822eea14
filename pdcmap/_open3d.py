"""Import Open3D (the ``open3d-cpu`` wheel) on machines without a system libusb.

Open3D's Python module links against ``libusb-1.0.so.0`` (for its RealSense support),
which minimal Linux images lack. The ``libusb-package`` wheel ships that library; loading
it globally first lets ``import open3d`` succeed without any system package.
"""

from __future__ import annotations

import ctypes
import functools


@functools.lru_cache(maxsize=1)
def open3d():
    """Return the ``open3d`` module, preloading the bundled libusb when needed."""
    try:
        import open3d as o3d  # noqa: F401
    except ImportError as exc:
        if "libusb" not in str(exc):
            raise
        import libusb_package

        ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
        import open3d as o3d
    return o3d
