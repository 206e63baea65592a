#!/usr/bin/env bash
# Regenerates every committed result under results/ and the generated parts of README.md, in one
# process per command, one after the other (timings need the machine to themselves). About 13 minutes
# on 2 cores (2-core AMD EPYC: bench 2.9 min, the ten sweeps 6.5 min with field at 512² 4 of them).
# configs/field.yaml's JOD needs the `vdp` extra, so it is installed here.
set -euo pipefail
export SHADELAB_EXTRAS="${SHADELAB_EXTRAS:-dev,vdp}"
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
rm -rf results/paper results/bench
shadelab bench
shadelab paper
SWEEPS="quick density specular bunny beyond ggx mitsuba analytic field shadows"
for name in $SWEEPS; do
  # Start clean (stale plots and images would linger), but keep the ground-truth cache.
  find "results/$name" -mindepth 1 -maxdepth 1 ! -name cache -exec rm -rf {} + 2>/dev/null || true
  shadelab run "configs/$name.yaml" --no-progress
done
shadelab report results/quick
shadelab table results/quick/results.csv --by n --columns mean_rel_err,p99_rel_err,exact_evals_per_px,frame_speedup,speedup \
  --into README.md --marker quick
shadelab embed results/paper/readme_section.md --into README.md --marker paper
# where each sweep's time went, from the manifests just written
python scripts/phase_table.py $SWEEPS > results/phases.md.new  # an error keeps the last table
mv results/phases.md.new results/phases.md
shadelab embed results/phases.md --into README.md --marker phases
