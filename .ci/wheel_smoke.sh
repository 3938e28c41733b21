#!/usr/bin/env bash
# Wheel smoke test: build a wheel, install it (non-editable) into a fresh venv and run the
# commands that need package data from a directory outside the source tree.  An editable
# install or a run from the repository root would hide a file that the wheel does not carry.
#
# The wheel is built the way `pip install .` builds it (an isolated build environment with the
# build-system requirements of pyproject.toml, fetched from the package index).  Third-party
# runtime dependencies are reused from the site-packages of the interpreter that runs this
# script — the active virtual environment's when there is one, not its base interpreter's — so
# that the venv needs no large downloads: a .pth file in the smoke venv appends those directories
# to its path (a plain path entry, so their own .pth hooks, such as an editable install of
# qftsynth, are not run).  qftsynth itself is installed from the wheel with --no-deps
# --force-reinstall and the script fails unless the imported qftsynth is the venv's copy.
#
# Usage: .ci/wheel_smoke.sh [PYTHON]   (default: python3)
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
python=${1:-python3}
unset PYTHONPATH
export MPLBACKEND=Agg

work=$(mktemp -d "${TMPDIR:-/tmp}/qftsynth-wheel.XXXXXX")
trap 'rm -rf "$work"' EXIT
echo "+ work dir $work"

# build from a clean copy of the tracked files: a stale build/ or egg-info in the checkout
# must not leak into the wheel
git -C "$repo" ls-files -z | (cd "$repo" && xargs -0 tar -cf - ) | (mkdir -p "$work/src" && tar -xf - -C "$work/src")
"$python" -m pip wheel --no-deps --quiet -w "$work/dist" "$work/src"
wheel=$(ls "$work"/dist/qftsynth-*.whl)
echo "+ built $(basename "$wheel")"

"$python" -m venv "$work/venv"
venv_py="$work/venv/bin/python"
deps=$("$python" -c 'import sysconfig; p = sysconfig.get_paths(); print("\n".join(dict.fromkeys([p["purelib"], p["platlib"]])))')
venv_site=$("$venv_py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
printf '%s\n' "$deps" > "$venv_site/qftsynth_smoke_dependencies.pth"
echo "+ dependencies from $(echo "$deps" | tr '\n' ' ')"
"$venv_py" -m pip install --quiet --no-deps --force-reinstall "$wheel"

run=$work/run
mkdir -p "$run"
cd "$run"

# the imported package must be the wheel's copy inside the venv, not a source tree or an
# editable install of the interpreter's site-packages
"$venv_py" - "$work/venv" <<'EOF'
import sys
from pathlib import Path

import qftsynth

where = Path(qftsynth.__file__).resolve()
venv = Path(sys.argv[1]).resolve()
if venv not in where.parents:
    sys.exit(f"qftsynth imported from {where}, not from the venv {venv}")
print(f"+ qftsynth imported from {where}")
EOF

qft="$work/venv/bin/qftsynth"
test -x "$qft"

set -x
"$venv_py" -c "import qftsynth.gbt as g; assert g.load_data()['modes']['az']['selected']"
"$qft" synth "$repo/problems/toolbox_ex2.toml" --out "$run/ex2"
test -s "$run/ex2/design.json"
"$qft" model gbt --quick --out "$run/model_gbt"
test -d "$run/model_gbt"
"$qft" compare "$repo/problems/gbt_az.toml" \
    "$repo/problems/designs/gbt_az_legacy_pid.json" \
    "$repo/problems/designs/gbt_az_synth.json" --out "$run/compare"
test -s "$run/compare/compare.json"
set +x
echo "wheel smoke test passed"
