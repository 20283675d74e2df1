"""`import artimodel` (and its array subpackages) stays light: no pybullet, rosbags or pyplot."""

import subprocess
import sys


def test_import_does_not_pull_heavy_optional_dependencies():
    code = (
        "import sys, artimodel, artimodel.vision, artimodel.kinematics, artimodel.haptics, "
        "artimodel.io, artimodel.sim, artimodel.plots, artimodel.pipeline\n"
        "bad = [m for m in ('pybullet', 'rosbags', 'matplotlib.pyplot') if m in sys.modules]\n"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"imported at import time: {out.stdout.strip()}"
