#!/usr/bin/env bash
# Set up the project in ./.venv (idempotent). Needs only the package registries.
# torch is installed first, pinned, so pip takes the local CPU build and no
# later requirement (torch>=2.2) pulls a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
if ! python -c "import torch" 2>/dev/null; then
    python -m pip install -q "torch==2.13.0"
fi
python -m pip install -q -e ".[test]"
echo "setup: done ($(python --version), torch $(python -c 'import torch; print(torch.__version__)'))"
