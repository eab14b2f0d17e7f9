#!/usr/bin/env bash
# The README's main-job command: set up the environment if needed (venv, pinned wheels, package
# build; idempotent, as for the tests), then run the demo: planner, simulated robot and recorder
# on the paper's example 6.1, everything in one run folder. Arguments go to the demo verb
# (see `scripts/run_demo.sh --help`), e.g. --example 6_2_straight_line, --target X Y Z, --out DIR.
set -eo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m ctcr_planner demo "$@"
