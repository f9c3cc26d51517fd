#!/usr/bin/env bash
# Checks that the aarch64 runtime's fixed-point step is vectorised: disassembles the NEON
# kernel functions in a built aarch64 binary and requires the NEON instructions each is
# written around.
#
#   scripts/check-neon.sh [BINARY]    # default dist/aarch64/pushsense-runtime
#
# * kernel::neon::matvec (the hot loop, O(hidden²)): at least 16 smlal (int16 × int16 → int32
#   multiply-accumulate, 4 lanes each: the group of 32 rows unrolled) and addp (the final
#   pairwise sums).
# * kernel::neon::requantise: smull/smull2 (32 × 32 → 64), urshl (rounding shift), sqxtn
#   (saturating narrow).
# Both are #[inline(never)], so they keep their symbols (dist/ strips debug info only).
# Needs: rustup component add llvm-tools (llvm-objdump).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-dist/aarch64/pushsense-runtime}
die() {
    echo "check-neon: FAIL: $*" >&2
    exit 1
}
TOOLS="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin"
[[ -x $TOOLS/llvm-objdump ]] || die "llvm-objdump not found in $TOOLS: rustup component add llvm-tools"
[[ -f $BIN ]] || die "$BIN not found (scripts/jetson-dist.sh builds it)"
disassembly=$("$TOOLS/llvm-objdump" -d --no-show-raw-insn --demangle "$BIN")

# Prints the instruction mnemonics of the function whose demangled name contains $1.
body() {
    awk -v want="$1" '
        /^[0-9a-f]+ <.*>:$/ { inside = index($0, want) > 0; found += inside; next }
        inside && NF >= 2 { split($0, f, "\t"); if (f[2] != "") print f[2] }
        END { if (!found) exit 3 }' <<<"$disassembly"
}
check() {
    local name=$1
    shift
    local mnemonics
    mnemonics=$(body "pushsense_core::kernel::neon::$name") || die "no $name symbol in $BIN"
    local report="$name: $(wc -l <<<"$mnemonics") instructions"
    for spec in "$@"; do
        # INSN or INSN:MIN_COUNT
        local insn=${spec%%:*} min=1 n
        [[ $spec == *:* ]] && min=${spec#*:}
        n=$(grep -cx "$insn" <<<"$mnemonics" || true)
        ((n >= min)) || die "$name has $n $insn instructions (at least $min expected): not vectorised as written"
        report+=", $n $insn"
    done
    echo "$report"
}
check matvec smlal:16 addp
check requantise smull smull2 urshl sqxtn
echo "check-neon: the NEON kernels in $BIN are vectorised"
