#!/usr/bin/env bash
# Stages what tools/device_train.py needs on a lent device machine, whose python3 (3.12) has
# torch, h5py and scipy but none of mcap, manifold3d, lz4 and zstandard: their wheels, at the
# versions pyproject.toml pins, and DATA's train and val objects. Writes .device/ (ignored);
# carry `.device` and `cgdf/_kin.abi3.so` (abi3: it loads under 3.12). Usage:
#   bash tools/device_stage.sh [DATA]        # DATA: data/proc120
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:-data/proc120}
py=${PYTHON:-python}
rm -rf .device && mkdir -p .device/wheels
pins=$(for name in mcap manifold3d lz4 zstandard; do
  grep -o "\"$name==[^\";]*" pyproject.toml | tr -d '"' || true
done)
# lz4 and zstandard come with mcap's compression; they are not pinned directly.
for name in lz4 zstandard; do
  echo "$pins" | grep -q "^$name==" || pins="$pins $name==$($py -c "import importlib.metadata as m; print(m.version('$name'))")"
done
$py -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .device/wheels $pins
names=$($py -c "import json; s = json.load(open('$data/split.json')); print(' '.join(f'grasps/{n}.h5' for n in s['train'] + s['val']))")
tar czf .device/data.tgz -C "$data" split.json $names
# What travels: the tracked tree, untracked files git does not ignore, and the carried paths.
tree=$( (git ls-files -z; git ls-files -z --others --exclude-standard) | xargs -0 cat | wc -c)
carried=$(du -cb .device cgdf/_kin.abi3.so | tail -1 | cut -f1)
size=$((tree + carried))
echo "staged: $(ls .device/wheels | wc -l) wheels, $(du -h .device/data.tgz | cut -f1) of data;" \
  "$((size / 1048576)) MiB travel with the tree (the limit: 64)"
[ "$size" -le $((63 * 1048576)) ] || { echo "over the device's 64 MiB limit" >&2; exit 1; }
