#!/usr/bin/env bash
# The ARM tier: builds mial for aarch64-unknown-linux-gnu (the deployable release binary)
# and runs the ARM test tier under qemu-user, from a Debian unstable chroot that carries a
# Rust toolchain with the aarch64 standard library, the cross linker and qemu.
#
#   .ci/aarch64.sh            set up (once), build, test
#   .ci/aarch64.sh build      set up and build the release binary only
#
# Idempotent: the chroot is cached outside the repository (MIAL_ARM_ROOT, default
# ~/.cache/mial-aarch64/root) and reused; the repository is bind-mounted into it, and the
# build goes to target/ as usual (target/aarch64-unknown-linux-gnu/). Needs root (debootstrap,
# chroot, mount) and the Debian mirror apt already uses. Timings: docs/arm.md.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
root="${MIAL_ARM_ROOT:-$HOME/.cache/mial-aarch64/root}"
mirror="${MIAL_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
target=aarch64-unknown-linux-gnu
# Extra cargo features for the binary, e.g. MIAL_ARM_FEATURES=multithread for a 4-core board.
features="${MIAL_ARM_FEATURES:+--features $MIAL_ARM_FEATURES}"
step() { printf '\n== %s (%s)\n' "$1" "$(date +%T)"; }

setup() {
    if [ -x "$root/usr/bin/cargo" ] && [ -x "$root/usr/bin/qemu-aarch64" ]; then
        return
    fi
    step "chroot: debootstrap sid into $root"
    command -v debootstrap >/dev/null || apt-get install -y debootstrap
    mkdir -p "$root"
    [ -x "$root/bin/sh" ] || debootstrap --variant=minbase sid "$root" "$mirror"
    step "chroot: toolchain"
    mount_all
    # The mirror serves sid's Release file past its Valid-Until date.
    chroot "$root" sh -c "dpkg --add-architecture arm64 &&
        apt-get -o Acquire::Check-Valid-Until=false update &&
        DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
            rustc cargo libstd-rust-dev:arm64 gcc-aarch64-linux-gnu libc6-dev-arm64-cross \
            qemu-user ca-certificates"
    # cargo must trust what the host trusts to reach the crate registry.
    if compgen -G "/usr/local/share/ca-certificates/*" >/dev/null; then
        cp /usr/local/share/ca-certificates/* "$root/usr/local/share/ca-certificates/"
        chroot "$root" update-ca-certificates
    fi
}

mount_all() {
    mountpoint -q "$root/proc" || mount -t proc proc "$root/proc"
    mkdir -p "$root/mial" "$root/cargo-home"
    mountpoint -q "$root/mial" || mount --bind "$repo" "$root/mial"
    cp -f /etc/resolv.conf "$root/etc/resolv.conf" 2>/dev/null || true
}

in_root() {
    chroot "$root" env -i PATH=/usr/bin:/bin HOME=/root CARGO_HOME=/cargo-home \
        CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
        CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
        CARGO_TERM_COLOR=never "$@" sh -c "cd /mial && $CMD"
}

setup
mount_all
step "build: release binary for $target"
CMD="cargo build --release --locked --target $target $features" in_root
ls -l "$repo/target/$target/release/mial"
[ "${1:-}" = build ] && exit 0

step "build: the test binary for $target (release-optimised: tract under emulation is slow)"
CMD="cargo test --release --locked --target $target --no-run" in_root

# Under user-mode emulation, every test whose point is real time (deadlines, a pty peer's
# timing, a 5 Hz loop) is skipped and named here, as are those that run the mial binary as a
# child (the chroot has no binfmt_misc entry to exec an aarch64 child) and the Table I accuracy
# check (1024 scenes through the model: the better part of an hour emulated; golden parity
# checks the same arithmetic on the bundles below); the rest run as on x86.
skipped=(pipeline:: swap:: soak:: tasks:: allocations:: fake_magician:: hses::mial_run cli::
    hostile::command_line_paths hostile::inspect_exits synth::synth_command eval::)
echo "skipped under qemu (real-time margins, the real-time loop, an aarch64 child process, 1024 scenes):"
printf '  %s\n' "${skipped[@]}"
skip_args=$(printf -- '--skip %s ' "${skipped[@]}")

step "tests: localizer and fused-ELU kernels, NEON forced"
CMD="MIAL_LOCALIZE_KERNEL=neon cargo test --release --locked --target $target -- localize fused_ops" in_root
step "tests: the ARM tier (kernels auto-detected)"
bundles=parity-none,parity-one-hot,parity-coord,parity-score,paper-score-120,loc-fc-n32,loc-conv-n32,il-reach-score
CMD="MIAL_PARITY_BUNDLES=$bundles cargo test --release --locked --target $target -- $skip_args" in_root
step "done"
