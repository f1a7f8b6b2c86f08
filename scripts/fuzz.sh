#!/usr/bin/env bash
# Bounded-time fuzzing of the input parsers (see docs/reliability.md).
#   bash scripts/fuzz.sh [SECONDS_PER_TARGET] [--engine atheris] [--seed N]
# Runs every target for the given time (default 60 s), writes findings (input +
# traceback) and a JSON report per target under $FUZZ_OUT (default runs/fuzz),
# and exits non-zero when any target found something.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh >/dev/null
. .venv/bin/activate
case " $* " in *" atheris "*) python -m pip install -q -e ".[fuzz]" ;; esac
per_target_s=${1:-60}
shift || true
out=${FUZZ_OUT:-runs/fuzz}
status=0
for target in carmen world world-pgm mapserver tum relations; do
    python -m cslam.fuzz "$target" --seconds "$per_target_s" --out "$out" "$@" || status=1
done
if [ "$status" -ne 0 ]; then
    echo "fuzz: findings above; inputs and tracebacks in $out (re-run one: python -m cslam.fuzz TARGET --reproduce FILE)"
fi
exit $status
