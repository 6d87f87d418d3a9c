#!/usr/bin/env bash
# Two clones of this repository built in turn into one target folder: each build must embed its own
# shaders (build.rs reruns when GRASP_GPU_CHECKOUT, set by scripts/setup.sh, changes). Clone b gets a
# marker comment in a shader, dated in the past so that file times alone would call the build fresh.
#   bash tools/check_two_checkouts.sh      # two crate builds; exit 0 when each build has its own shaders
set -euo pipefail
src="$(cd "$(dirname "$0")/.." && pwd)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
git clone -q "$src" "$tmp/a"
git clone -q "$src" "$tmp/b"
echo "// checkout b" >> "$tmp/b/shaders/present.wgsl"
touch -d '2000-01-01' "$tmp/b/shaders/present.wgsl" "$tmp/b/shaders"
# The assembled present.wgsl this build embedded (build.rs writes it to its OUT_DIR).
embedded() {
    (cd "$1" && source scripts/setup.sh && cargo build --release --quiet --message-format=json) |
        python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "build-script-executed" and m["package_id"].find("grasp-gpu") >= 0:
        print(m["out_dir"] + "/shaders/present.wgsl")'
}
for round in a b a; do
    out="$(embedded "$tmp/$round")"
    if grep -q "checkout b" "$out"; then has=b; else has=a; fi
    echo "built checkout $round: embeds checkout $has's shaders"
    [ "$has" = "$round" ] || { echo "FAIL: checkout $round runs checkout $has's shaders" >&2; exit 1; }
done
echo "ok: each build embedded its own checkout's shaders"
