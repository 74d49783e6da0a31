#!/usr/bin/env bash
# Provision MuJoCo 3.17.0 into .mujoco/ (git-ignored) from the official PyPI wheel.
#
# Why a wheel: Debian's libmujoco-dev is 2.2.2, too old for mujoco-rs 7.0.0+mj-3.17.0; the
# `mujoco==3.17.0` wheel ships a self-contained libmujoco.so.3.17.0 and its headers.
# Idempotent: when .mujoco/lib/libmujoco.so.3.17.0 exists with the pinned hash, it does nothing.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
dest="$root/.mujoco"
version=3.17.0
# Pinned: the cp311 manylinux_2_28 wheel, and the library inside it (identical in every wheel).
wheel_sha256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874
lib_sha256=23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad
lib="$dest/lib/libmujoco.so.$version"

die() { echo "setup-mujoco: error: $*" >&2; exit 1; }

if [ -f "$lib" ] && [ "$(sha256sum "$lib" | cut -d' ' -f1)" = "$lib_sha256" ] \
   && [ -L "$dest/lib/libmujoco.so" ] && [ -f "$dest/include/mujoco/mujoco.h" ]; then
  exit 0
fi

py=$(command -v python3 || true)
[ -n "$py" ] || die "python3 is required to fetch the MuJoCo wheel (install python3 and python3-pip)"
"$py" -m pip --version >/dev/null 2>&1 || die "pip is required to fetch the MuJoCo wheel (apt-get install python3-pip)"

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo "setup-mujoco: fetching mujoco==$version wheel" >&2
"$py" -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.11 \
  --implementation cp --platform manylinux_2_28_x86_64 "mujoco==$version" -d "$tmp" \
  || die "pip could not download mujoco==$version"
whl=$(ls "$tmp"/mujoco-"$version"-*.whl 2>/dev/null | head -1)
[ -n "$whl" ] || die "pip reported success but no mujoco-$version wheel is in $tmp"
got=$(sha256sum "$whl" | cut -d' ' -f1)
[ "$got" = "$wheel_sha256" ] || die "sha256 of $(basename "$whl") is $got, expected $wheel_sha256 (refusing to use it)"

"$py" - "$whl" "$tmp/x" <<'PY'
import sys, zipfile
whl, out = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(whl) as z:
    members = [n for n in z.namelist()
               if n == "mujoco/libmujoco.so.3.17.0" or n.startswith("mujoco/include/mujoco/")]
    z.extractall(out, members)
PY
got=$(sha256sum "$tmp/x/mujoco/libmujoco.so.$version" | cut -d' ' -f1)
[ "$got" = "$lib_sha256" ] || die "sha256 of libmujoco.so.$version is $got, expected $lib_sha256"

rm -rf "$dest.partial"
mkdir -p "$dest.partial/lib"
mv "$tmp/x/mujoco/libmujoco.so.$version" "$dest.partial/lib/"
mv "$tmp/x/mujoco/include" "$dest.partial/include"
ln -s "libmujoco.so.$version" "$dest.partial/lib/libmujoco.so"
rm -rf "$dest"
mv "$dest.partial" "$dest"   # appears whole or not at all
echo "setup-mujoco: MuJoCo $version installed in $dest" >&2
