#!/usr/bin/env bash
# Regenerate docs/results.md: run the experiments (JSON into runs/results/), then render.
# Usage: scripts/results.sh [MUS_HIL_BIN]   (default: mus-hil on PATH). Takes ~30 minutes on the shared 2-vCPU reference machine.
set -euo pipefail
cd "$(dirname "$0")/.."
MUS=${1:-mus-hil}
PY=${PYTHON:-python3}
OUT=runs/results
mkdir -p "$OUT"
"$MUS" experiment table1 --json "$OUT/table1_direct.json" --plots "$OUT/plots"
"$MUS" experiment table1 --mode lockstep --json "$OUT/table1_lockstep.json"
"$MUS" experiment table1 --duration 60 --json "$OUT/table1_60s.json"
"$MUS" experiment table1 --seed 2 --json "$OUT/table1_seed2.json"
"$MUS" experiment variants --json "$OUT/variants.json"
"$MUS" experiment variants --variants default,coupled_quadratic --seed 2 --json "$OUT/variants_seed2.json"
"$MUS" experiment variants --variants default,coupled_quadratic --seed 3 --json "$OUT/variants_seed3.json"
"$MUS" experiment variants --variants default,coupled_quadratic --substeps 20 --json "$OUT/variants_substeps20.json"
"$MUS" experiment robustness --json "$OUT/robustness.json"
"$MUS" experiment table1 --rig mus_hil/rigs/mus_3dof.toml --json "$OUT/table1_3dof.json"
"$MUS" experiment table1 --rig mus_hil/rigs/mus_3dof.toml --seed 2 --json "$OUT/table1_3dof_seed2.json"
# The paper's R on the 3-DOF rig is expected to stop every run (exit 1): the table records how.
"$MUS" experiment table1 --rig mus_hil/rigs/mus_3dof.toml --controllers acd,nzs,nzs-et \
    --critic-set 'r=[0.97, 0.97, 0.97]' --critic-set 'r_cross=[0.97, 0.97, 0.97]' --json "$OUT/table1_3dof_paper_r.json" || true
"$MUS" experiment variants --rig mus_hil/rigs/mus_3dof.toml \
    --variants default,quadratic_basis,offaxis_centres,coupled_quadratic,coupled_quadratic_no_jtf --json "$OUT/variants_3dof.json"
for RIG in odrive-2dof odrive-2dof-estimate; do      # joint torque: a sensor node vs the drive's estimate
  "$MUS" experiment table1 --rig "mus_hil/rigs/$RIG.toml" --controllers acd,nzs,pd --json "$OUT/table1_$RIG.json"
  "$MUS" experiment table1 --rig "mus_hil/rigs/$RIG.toml" --controllers nzs-et,oracle --json "$OUT/table1_extra_$RIG.json"
done
# The full coupling map is a background campaign of ~2 h on 2 cores (5,400 runs; resumable: runs/map-cache), so only with MAP=1.
if [ "${MAP:-0}" = 1 ]; then
  "$MUS" experiment map --json "$OUT/map.json" --plots "$OUT/plots/map"
  mkdir -p docs/figures/map && cp "$OUT"/plots/map/*.png docs/figures/map/   # results.md shows these
fi
"$PY" scripts/render_results.py "$OUT" docs/results.md
