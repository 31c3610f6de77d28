"""The shipped Fast DDS profile for camera-sized messages (docs/node.md, "Large images").

Stock Fast DDS has a 512 kB shared-memory segment per process, smaller than one camera
image, so images go over fragmented UDP and best-effort readers lose most of them.
`config/fastdds_large_images.xml` (installed to `share/semarflow_ros/config/`) sets a
32 MB segment and 4 MB UDP buffers. Fast DDS reads it from the environment variable
`FASTRTPS_DEFAULT_PROFILES_FILE` when a process creates its first participant, so it
must be set before `rclpy.init` - and in every process on the path (camera driver,
flow_node, consumers). `use_default_profile` sets it for this process unless the user
has set it; set to an empty value it is removed, which keeps Fast DDS's defaults (the
opt-out; an empty path would make Fast DDS log an XML parser error).
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping
from pathlib import Path

ENV_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
PROFILE_NAME = "fastdds_large_images.xml"
PACKAGE = "semarflow_ros"


def profile_path() -> Path | None:
    """Where the shipped profile is: the ament share directory of an installed package,
    the prefix's share directory (pip install), or the source checkout's `config/`."""
    candidates: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / "config")
    except Exception:  # not on a ROS install, or the package is not in the ament index
        pass
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    candidates.append(Path(__file__).resolve().parents[1] / "config")
    for folder in candidates:
        path = folder / PROFILE_NAME
        if path.is_file():
            return path
    return None


def export_line() -> str:
    """The shell line that gives a process (camera driver, consumer) the profile."""
    path = profile_path()
    where = str(path) if path is not None else f"<prefix>/share/{PACKAGE}/config/{PROFILE_NAME}"
    return f"export {ENV_VAR}={where}"


def use_default_profile(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Set `FASTRTPS_DEFAULT_PROFILES_FILE` to the shipped profile unless already set.

    Returns the profile now in effect (the user's, the shipped one, or None when the user
    opted out with an empty value or the file cannot be found).
    """
    env = os.environ if environ is None else environ
    if ENV_VAR in env:
        if not env[ENV_VAR]:
            del env[ENV_VAR]
            return None
        return env[ENV_VAR]
    path = profile_path()
    if path is None:
        return None
    env[ENV_VAR] = str(path)
    return str(path)
