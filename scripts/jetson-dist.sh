#!/usr/bin/env bash
# Cross-builds the deployable binaries for the Jetson (aarch64 Linux, JetPack 5 and 6) into
# dist/aarch64/ and checks that none needs a glibc newer than the robot's.
#
#   scripts/jetson-dist.sh     # → dist/aarch64/{pushsense-runtime,drive-sim,pushsense-bridge,pushsense-latency,pushsense-controller,pushsense-ros2}
#
# The deployables (runtime, simulated drive, hardware bridge, controller, ROS 2 node) and the
# latency harness, to measure on the robot (tools/README.md, "Latency harness").
#
# The glibc trap: Debian 12's cross glibc is 2.36, so a plain `cargo build --target
# aarch64-unknown-linux-gnu` links symbols versioned up to GLIBC_2.34, and the binary refuses to
# start on JetPack 5 (Ubuntu 20.04, glibc 2.31). cargo-zigbuild links against glibc 2.31's
# symbol versions instead (target suffix `.2.31`); the check below reads every binary's
# version-needs section and fails if any GLIBC_x.y exceeds the bound.
#
# Needs: rustup target aarch64-unknown-linux-gnu, `pip install ziglang cargo-zigbuild`,
# `rustup component add llvm-tools` (llvm-strip) and binutils' readelf (any ELF). One cargo
# invocation builds every binary, so the fat-LTO release dependencies are built once.
# The copies in dist/ have their debug info stripped (symbols kept, for backtraces); the
# unstripped binaries stay in target/aarch64-unknown-linux-gnu/release/.
set -euo pipefail
cd "$(dirname "$0")/.."

GLIBC_MAX=2.31 # JetPack 5 (Ubuntu 20.04); JetPack 6 has 2.35.
TRIPLE=aarch64-unknown-linux-gnu
PACKAGES=(pushsense-runtime drive-sim pushsense-bridge pushsense-tools pushsense-controller pushsense-ros2)
BINARIES=(pushsense-runtime drive-sim pushsense-bridge pushsense-latency pushsense-controller pushsense-ros2)
OUT=dist/aarch64

die() {
    echo "jetson-dist: error: $*" >&2
    exit 1
}

command -v cargo-zigbuild >/dev/null ||
    die "cargo-zigbuild not found: pip install ziglang cargo-zigbuild"
command -v readelf >/dev/null || die "readelf not found: apt-get install binutils"
rustup target list --installed | grep -qx "$TRIPLE" ||
    die "the $TRIPLE target is not installed: rustup target add $TRIPLE"
TOOLS="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin"
STRIP="$TOOLS/llvm-strip"
[[ -x $STRIP ]] || die "llvm-strip not found in $TOOLS: rustup component add llvm-tools"

TARGET_DIR=$(cargo metadata --format-version 1 --no-deps |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')

select=()
for p in "${PACKAGES[@]}"; do select+=(-p "$p"); done
for b in "${BINARIES[@]}"; do select+=(--bin "$b"); done
echo "== cargo zigbuild --release --locked --target $TRIPLE.$GLIBC_MAX ${select[*]}"
start=$(date +%s)
cargo zigbuild --release --locked --target "$TRIPLE.$GLIBC_MAX" "${select[@]}"
echo "   built in $(($(date +%s) - start)) s"

# Assemble in a temporary directory, check, then replace dist/aarch64 in one rename.
staging="$OUT.tmp"
rm -rf "$staging"
trap 'rm -rf "$staging"' EXIT
mkdir -p "$staging"
for b in "${BINARIES[@]}"; do
    src="$TARGET_DIR/$TRIPLE/release/$b"
    [[ -f $src ]] || die "$src was not built"
    "$STRIP" --strip-debug -o "$staging/$b" "$src"
done

echo "== glibc check (bound GLIBC_$GLIBC_MAX), sizes"
failed=0
printf '%-20s %-10s %-13s %12s  %s\n' binary machine "max GLIBC" bytes "needs the max"
for b in "${BINARIES[@]}"; do
    f="$staging/$b"
    machine=$(readelf -h "$f" | sed -n 's/^ *Machine: *//p')
    [[ $machine == AArch64 ]] || die "$b is not an AArch64 ELF ($machine)"
    # Every version the binary needs (the .gnu.version_r section), highest last.
    versions=$(readelf -W --version-info "$f" | sed -n 's/.*Name: GLIBC_\([0-9.]*\).*/\1/p' | sort -uV)
    [[ -n $versions ]] || die "$b needs no GLIBC version at all: not a glibc binary?"
    max=$(tail -n 1 <<<"$versions")
    symbols=$(readelf -W --dyn-syms "$f" | { grep -o "[A-Za-z0-9_]*@GLIBC_$max\b" || true; } |
        sort -u | tr '\n' ' ')
    size=$(stat -c %s "$f")
    printf '%-20s %-10s GLIBC_%-7s %12s  %s\n' "$b" "$machine" "$max" "$size" "$symbols"
    if [[ $(printf '%s\n%s\n' "$max" "$GLIBC_MAX" | sort -V | tail -n 1) != "$GLIBC_MAX" ]]; then
        echo "jetson-dist: error: $b needs GLIBC_$max > $GLIBC_MAX (JetPack 5 would refuse it)" >&2
        failed=1
    fi
done
if ((failed)); then
    rm -rf "$staging"
    exit 1
fi
rm -rf "$OUT"
mv "$staging" "$OUT"
du -h "$OUT"/* | sed 's/^/   /'
echo "== $OUT ready: copy it to the robot (see README.md, \"Deploying to a Jetson\")"
