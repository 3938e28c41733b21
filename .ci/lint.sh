#!/usr/bin/env bash
# Lint and type-check as CI does: ruff's rules (pyproject.toml) and its formatter's check over the
# whole repository, mypy over the whole package (its file list in pyproject.toml).  Neither
# rewrites a file.  Installs the two tools with pip when they are missing.
#
# Usage: .ci/lint.sh [PYTHON]   (default: python3)
set -euo pipefail
cd "$(dirname "$0")/.."
python=${1:-python3}

# the versions of the lint extra of pyproject.toml
declare -A spec=([ruff]="ruff>=0.17" [mypy]="mypy>=2.4")
for tool in ruff mypy; do
  if ! "$python" -m "$tool" --version >/dev/null 2>&1; then
    echo "+ installing ${spec[$tool]}"
    "$python" -m pip install --quiet "${spec[$tool]}"
  fi
done

set -x
"$python" -m ruff --version
"$python" -m ruff check --no-fix .
"$python" -m ruff format --check .
"$python" -m mypy --version
"$python" -m mypy
