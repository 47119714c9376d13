#!/bin/bash
# Bring warp-lang (MuJoCo Warp's runtime, a 149 MB wheel) to the device machine, whose calls carry
# at most 64 MiB, the tracked working tree included. Run here, from the project root, after
# ../shared/device/fetch-wheels.sh filled .whl/:
#
#   bash benchmarks/warp_parts.sh
#
# It drops what a GPU does not need (warp-clang.so, Warp's CPU compiler; examples; tests), packs the
# rest as a 79 MB tar.xz and splits it in two: .wpb as large as one call holds beside the tree (less
# a margin for the tree's growth), .wpa the rest. Three back-to-back calls on one warm machine (each
# within idle_release_s of the last), each starting with `source benchmarks/device_env.sh`, carry
# .whl, then .wpa, then .wpb; the third joins, checks (.wpb/md5) and unpacks them. (.whl and .wpa
# no longer fit one call beside the tree since session 28.)
# If .wpa and .wpb of this VERSION are here and match .wpb/md5, they are split again without a download: run this
# again when a call refuses .wpb because the tree has grown.
set -euo pipefail
VERSION=${VERSION:-1.18.0}  # the version mujoco-mjx[warp] 3.17 pins
MARGIN=${MARGIN:-6000000}  # bytes left for the tree to grow before .wpb must be split again
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [ -f .wpa/part.aa ] && [ -f .wpb/part.ab ] && [ -f .wpb/md5 ] && [ "$(cat .wpb/version 2>/dev/null)" = "$VERSION" ] \
        && [ "$(cat .wpa/part.aa .wpb/part.ab | md5sum | cut -d' ' -f1)" = "$(cat .wpb/md5)" ]; then
    cat .wpa/part.aa .wpb/part.ab > "$work/w.tar.xz"
else
    python3 -m pip download -q --no-deps "warp-lang==$VERSION" -d "$work"
    mkdir "$work/site" && (cd "$work/site" && unzip -q "$work"/warp_lang-*.whl && rm -rf warp/bin/warp-clang.so warp/examples warp/tests)
    tar cf - -C "$work/site" . | xz -T0 -9 > "$work/w.tar.xz"
fi
tree=$(git ls-files -z | du -cb --files0-from=- | tail -1 | cut -f1)
room=$(( 64 * 1024 * 1024 - tree - MARGIN - 100000 ))  # .wpb's md5 and the folders travel too
total=$(stat -c %s "$work/w.tar.xz")
first=$(( total - room ))
[ "$first" -gt 0 ] || first=1
if [ $(( first + tree )) -ge $(( 64 * 1024 * 1024 )) ]; then
    echo "warp_parts: the tree ($tree bytes) leaves too little room for two parts" >&2; exit 1
fi
md5sum < "$work/w.tar.xz" | cut -d' ' -f1 > "$work/md5"
rm -rf .wpa .wpb && mkdir .wpa .wpb
head -c "$first" "$work/w.tar.xz" > .wpa/part.aa
tail -c +"$((first + 1))" "$work/w.tar.xz" > .wpb/part.ab
mv "$work/md5" .wpb/md5
echo "$VERSION" > .wpb/version
du -sb .whl .wpa .wpb
