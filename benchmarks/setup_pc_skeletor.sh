#!/usr/bin/env bash
# A separate virtual environment with pc-skeletor, for the comparison that
# benchmarks/bench_skeleton.py prints when pc_skeletor is importable (issue 3: goal >= 50x faster).
#
#   benchmarks/setup_pc_skeletor.sh [VENV_DIR]      # default /tmp/pcsk-venv; about 1.5 GB
#   VENV_DIR/bin/python benchmarks/bench_skeleton.py --quick
#
# pc-skeletor pulls torch, dgl, open3d and mistree. It is kept out of the project's venv: mistree
# 1.2.0 builds Fortran with numpy.distutils (numpy < 2, setuptools < 60, gfortran), its
# utility_mst.f90 holds non-ASCII characters that f2py cannot read, and open3d needs libusb.
set -euo pipefail
VENV="${1:-/tmp/pcsk-venv}"
HERE="$(cd "$(dirname "$0")/.." && pwd)"
apt-get install -y -q gfortran libusb-1.0-0 libgomp1 >/dev/null
python3.11 -m venv "$VENV"
"$VENV/bin/pip" install -q --index-url https://download.pytorch.org/whl/cpu torch
"$VENV/bin/pip" install -q "numpy<2" "setuptools<60" wheel
work="$(mktemp -d)"
curl -sS -o "$work/mistree-1.2.0.tar.gz" \
  https://files.pythonhosted.org/packages/aa/73/e9b3cfe2214d23ebb1ce050c49d32298d8c2717288240325b0e4406ede46/mistree-1.2.0.tar.gz
tar xzf "$work"/mistree-1.2.0.tar.gz -C "$work"
for f in mistree/mst/utility_mst.f90 README.md; do
  iconv -f utf-8 -t ascii//TRANSLIT "$work/mistree-1.2.0/$f" >"$work/tmp" && mv "$work/tmp" "$work/mistree-1.2.0/$f"
done
"$VENV/bin/pip" install -q --no-build-isolation "$work/mistree-1.2.0"
"$VENV/bin/pip" install -q pc-skeletor
"$VENV/bin/pip" install -q --no-build-isolation -e "$HERE" "numpy<2"
"$VENV/bin/python" -c "import pc_skeletor, artimodel; print('pc-skeletor ready in $VENV')"
