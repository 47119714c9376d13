#!/bin/bash
# Bring warp-lang (MuJoCo Warp's runtime, a 149 MB wheel) to the device machine, whose calls carry
# at most 64 MiB. Run here, from the project root, after ../shared/device/fetch-wheels.sh filled .whl/:
#
#   bash benchmarks/warp_parts.sh
#
# It drops what a GPU does not need (warp-clang.so, Warp's CPU compiler; examples; tests), packs the
# rest as a 79 MB tar.xz and splits it so that call 1 carries .whl + .wpa (<= 64 MiB) and call 2 .wpb.
# Call 1 keeps its part on the warm machine and call 2 (within idle_release_s of call 1) joins,
# checks (.wpb/md5) and unpacks both: `source benchmarks/device_env.sh` at the start of each call.
# If the tree has outgrown the room left for it, run this again, or carry .whl's wheels one by one
# without glfw and pyopengl (rendering only, 3.4 MB).
set -euo pipefail
VERSION=${VERSION:-1.18.0}  # the version mujoco-mjx[warp] 3.17 pins
work=$(mktemp -d)
python3 -m pip download -q --no-deps "warp-lang==$VERSION" -d "$work"
mkdir "$work/site" && (cd "$work/site" && unzip -q "$work"/warp_lang-*.whl && rm -rf warp/bin/warp-clang.so warp/examples warp/tests)
tar cf - -C "$work/site" . | xz -T0 -9 > "$work/w.tar.xz"
tree=$(git ls-files -z | xargs -0 du -cb | tail -1 | cut -f1)
room=$(( 64 * 1024 * 1024 - $(du -sb .whl | cut -f1) - tree - 2000000 ))  # the working tree travels too, and grows
rm -rf .wpa .wpb && mkdir .wpa .wpb
head -c "$room" "$work/w.tar.xz" > .wpa/part.aa
tail -c +"$((room + 1))" "$work/w.tar.xz" > .wpb/part.ab
md5sum < "$work/w.tar.xz" | cut -d' ' -f1 > .wpb/md5
du -sb .whl .wpa .wpb
rm -rf "$work"
