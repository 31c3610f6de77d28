"""The package builds with colcon and is found the way `ros2 run` finds it.

`ros2 run semarflow_ros flow_node` resolves the package prefix through the ament index
and runs `<prefix>/lib/semarflow_ros/flow_node`; this test builds into a temporary
install space and checks exactly that.
"""

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def test_colcon_build_registers_package_and_installs_executables(tmp_path):
    colcon = BIN / "colcon"
    assert colcon.exists(), "colcon is not installed in the environment (make test installs it)"
    proc = subprocess.run(
        [str(colcon), "--log-base", str(tmp_path / "log"), "build", "--paths", str(REPO),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    prefix = tmp_path / "install" / "semarflow_ros"
    pyver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    site = prefix / "lib" / pyver / "site-packages"
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), PYTHONPATH=str(site))

    lookup = subprocess.run(
        [sys.executable, "-c",
         "from ament_index_python.packages import get_package_prefix, get_package_share_directory;"
         "print(get_package_prefix('semarflow_ros'));"
         "print(get_package_share_directory('semarflow_ros'))"],
        capture_output=True, text=True, env=env, timeout=60,
    )
    assert lookup.returncode == 0, lookup.stderr
    found_prefix, share = lookup.stdout.split()
    assert Path(found_prefix) == prefix
    assert (Path(share) / "package.xml").is_file()
    assert (Path(share) / "launch" / "flow_node.launch.py").is_file()
    assert (Path(share) / "config" / "flow_node.yaml").is_file()

    for exe in ("flow_node", "flow_lifecycle_node", "semarflow"):
        path = prefix / "lib" / "semarflow_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), f"{path} missing or not executable"
    # The installed copy (not the source tree) must start: run from tmp_path, installed
    # site-packages first on the path.
    run = subprocess.run(
        [str(prefix / "lib" / "semarflow_ros" / "flow_node"), "--help"],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "usage" in run.stdout.lower()
    which = subprocess.run(
        [sys.executable, "-c", "import semarflow_core, sys; print(semarflow_core.__file__)"],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=60,
    )
    assert which.stdout.strip().startswith(str(site)), which.stdout
