#!/usr/bin/env bash
# Speed of `crease sharpness` on 100,000 points, each model in turn in one run on this machine:
# `eval/sharpness_speed.sh [POINTS] [MODEL[+refine] ...]` (defaults 100000 and every model in
# models/manifest.json; MODEL alone is the network's field, `--no-refine`; `+refine` is the
# default field's refinement). The cloud is area-uniform samples of the shipped cad_block mesh with
# noise 1.5δ, without normals, so each run includes the PCA normals it needs; one JSON line per
# model with the wall-clock seconds of the whole command (read, normals, field, write).
set -euo pipefail
cd "$(dirname "$0")/.."
POINTS=${1:-100000}; shift || true
BIN=target/release/crease
cargo build --release --quiet
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(ls $PWD/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.1.* | head -1)}"
T=$(mktemp -d /tmp/crease-speed-XXXX); trap 'rm -rf "$T"' EXIT
MESH=${MESH:-../shared/data/meshes/cad_block.obj}
$BIN -q sample "$MESH" -o "$T/n.ply" --points "$POINTS" --noise 1.5 --seed 1
$BIN -q convert "$T/n.ply" "$T/in.bin"   # float32 x y z only: normals are part of the work
MODELS=("$@")
if [ ${#MODELS[@]} -eq 0 ]; then
  mapfile -t MODELS < <(python3 -c 'import json; [print(m["name"]) for m in json.load(open("models/manifest.json"))["models"]]')
fi
for m in "${MODELS[@]}"; do
  t0=$(date +%s%N)
  extra=(--no-refine); name="$m"
  if [[ "$m" == *+refine ]]; then name="${m%+refine}"; extra=(--refine); fi
  $BIN -q sharpness "$T/in.bin" -o "$T/out.ply" --model "$name" "${extra[@]}"
  t1=$(date +%s%N)
  python3 -c "import json,sys; print(json.dumps({'model': sys.argv[1], 'points': int(sys.argv[2]), 'seconds': round((int(sys.argv[4]) - int(sys.argv[3])) / 1e9, 2), 'cores': int(sys.argv[5])}))" "$m" "$POINTS" "$t0" "$t1" "$(nproc)"
done
