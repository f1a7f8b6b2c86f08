#!/usr/bin/env bash
# Set up and run only the tests marked slow (long simulations, whole real logs).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
python -m pytest -q -m slow "$@"
