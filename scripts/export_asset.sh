#!/usr/bin/env bash
# Copies what deployment needs of the run folder RUN into assets/NAME: config.json and the
# checkpoint's weights (model.bpk, consistency.bpk when present), counters (state.json) and
# observation-normaliser statistics (obs_norm.json when present). The optimiser, trainer state
# and manifest stay behind (tens of MB for a robot run), so the asset evaluates and deploys
# (rz_train eval, rz_agent, the drill) but cannot be resumed.
#   bash scripts/export_asset.sh runs/robots/smuzero_Hopper-v5_seed0 hopper_smuzero
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: export_asset.sh RUN NAME" >&2; exit 2; }
RUN="$1"; DEST="$(dirname "$0")/../assets/$2"
[ -f "$RUN/config.json" ] && [ -f "$RUN/checkpoint/model.bpk" ] \
  || { echo "export_asset.sh: $RUN is not a run folder with a checkpoint" >&2; exit 1; }
rm -rf "$DEST"
mkdir -p "$DEST/checkpoint"
cp "$RUN/config.json" "$DEST/"
for f in model.bpk consistency.bpk state.json obs_norm.json; do
  [ ! -f "$RUN/checkpoint/$f" ] || cp "$RUN/checkpoint/$f" "$DEST/checkpoint/"
done
du -sh "$DEST"
