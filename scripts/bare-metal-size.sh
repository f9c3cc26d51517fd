#!/usr/bin/env bash
# Code size of the runtime core on a bare-metal target (thumbv7em-none-eabihf, Cortex-M4F):
# links scripts/bare-metal-size (the default model embedded, one estimator step per sample, no
# std, no allocator) and prints its sections with llvm-size, at opt-level 3 (the workspace's
# release setting) and "s" (size-optimised).
#
#   scripts/bare-metal-size.sh
#
# Needs: rustup target add thumbv7em-none-eabihf; rustup component add llvm-tools.
# Fails if .rodata does not hold the model and the activation tables (the step was linked
# away: the measurement would be meaningless).
set -euo pipefail
cd "$(dirname "$0")/bare-metal-size"

TARGET=thumbv7em-none-eabihf
die() {
    echo "bare-metal-size: error: $*" >&2
    exit 1
}
rustup target list --installed | grep -qx "$TARGET" ||
    die "the $TARGET target is not installed: rustup target add $TARGET"
TOOLS="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin"
[[ -x $TOOLS/llvm-size ]] || die "llvm-size not found in $TOOLS: rustup component add llvm-tools"
TARGET_DIR=$(cargo metadata --format-version 1 --no-deps |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
model_bytes=$(stat -c %s ../../models/default.pstable)
# The sigmoid (513) and tanh (1025) int16 tables.
tables_bytes=$(((513 + 1025) * 2))

for opt in 3 '"s"'; do
    cargo build --quiet --locked --release --target "$TARGET" --config "profile.release.opt-level=$opt"
    elf="$TARGET_DIR/$TARGET/release/pushsense-bare-metal-size"
    sizes=$("$TOOLS/llvm-size" -A "$elf")
    text=$(awk '$1 == ".text" {print $2}' <<<"$sizes")
    rodata=$(awk '$1 == ".rodata" {print $2}' <<<"$sizes")
    ram=$(awk '$1 == ".bss" || $1 == ".data" {s += $2} END {print s + 0}' <<<"$sizes")
    ((rodata >= model_bytes + tables_bytes)) ||
        die "opt-level ${opt//\"/}: .rodata is $rodata B, less than the model ($model_bytes B) and tables ($tables_bytes B)"
    echo "$TARGET opt-level=${opt//\"/}: .text $text B, .rodata $rodata B (default model $model_bytes B," \
        "activation tables $tables_bytes B), .data+.bss $ram B"
done
