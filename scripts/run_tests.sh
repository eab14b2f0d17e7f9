#!/usr/bin/env bash
# The README's test command: set up the environment if needed, then run the whole test suite.
# Extra arguments go to pytest (e.g. -k kinematics). Exit status is pytest's: non-zero when any
# test fails, and also when no test ran (pytest's exit 5).
#
# Workers (pytest-xdist): one more than the CPUs, at most 25 (each worker reserves 4 of the 100 test
# ROS domain ids: test/conftest.py). About a third of the suite's wall time is spent waiting on
# child processes and DDS discovery, so a 2-core machine runs 3 workers (measured: 50-61 s against
# 58-70 s with 2). CTCR_TEST_WORKERS overrides the count. The workers take the tests one at a time,
# longest first (order and groups: test/conftest.py, "scheduling"). A worker that crashes ends the
# run as a failure (--max-worker-restart 0): once, a replacement worker left this scheduler idle.
set -eo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$CTCR_ROOT"
workers="${CTCR_TEST_WORKERS:-$(( $(nproc) + 1 ))}"
(( workers <= 25 )) || workers=25
exec python -m pytest -n "$workers" --dist loadgroup --no-loadscope-reorder --max-worker-restart 0 "$@"
