#!/usr/bin/env bash
# The README's test command: set up the environment if needed, then run the whole test suite.
# Tests run on all cores (pytest-xdist -n auto). Extra arguments go to pytest (e.g. -k kinematics). Exit status is pytest's: non-zero when any
# test fails, and also when no test ran (pytest's exit 5).
set -eo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$CTCR_ROOT"
exec python -m pytest -n auto "$@"
