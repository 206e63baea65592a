#!/usr/bin/env bash
# The main job: set up if needed, then run the quick sweep into results/quick/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
exec shadelab run configs/quick.yaml "$@"
