#!/usr/bin/env bash
# The test suite: set up if needed, then run pytest (CPU only, no GPU needed).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
exec python -m pytest "$@"
