#!/bin/busybox sh
# PID 1 of the vcan guest (initramfs /init), built into the initramfs by tools/vcan-vm.
#
# It loads the virtio, 9p and CAN modules, mounts the host root read-only, the shared
# working tree writable and the control share, then chroots into the host root to create
# vcan0 and run the job. The per-run job lives in the control share, so one initramfs
# serves every run. Lines on the console that start with "vcan-vm-guest:" are the only
# ones tools/vcan-vm reads; the job's own output goes to files in the control share.
/bin/busybox mkdir -p /bin /proc /sys /dev /ctl /mnt/host
/bin/busybox --install -s /bin
export PATH=/bin

say() { echo "vcan-vm-guest: $*"; }
fail() {
    say "FAIL $*"
    [ -w /ctl ] && echo "$*" > /ctl/guest-error
    sync
    poweroff -f
}

mount -t proc proc /proc || fail "mount /proc"
mount -t sysfs sysfs /sys || fail "mount /sys"
mount -t devtmpfs devtmpfs /dev || fail "mount /dev"

while read -r module; do
    [ -n "$module" ] || continue
    insmod "/lib/modules/$module" || fail "insmod $module"
done < /lib/modules/load-order
say "modules loaded"

# msize: larger 9p messages make reading the host's Python and venv much faster.
P9="trans=virtio,version=9p2000.L,msize=512000"
mount -t 9p -o "$P9,cache=none" ctl /ctl || fail "mount 9p share ctl (the control directory)"
[ -r /ctl/params.sh ] || fail "control share has no params.sh"
. /ctl/params.sh

mount -t 9p -o "$P9,ro,cache=loose" hostroot /mnt/host || fail "mount 9p share hostroot (/ read-only)"

R=/mnt/host
mount -t proc proc "$R/proc" || fail "mount proc in the chroot"
mount -t sysfs sysfs "$R/sys" || fail "mount sysfs in the chroot"
mount -t devtmpfs devtmpfs "$R/dev" || fail "mount devtmpfs in the chroot"
mkdir -p "$R/dev/shm" "$R/dev/pts"
mount -t tmpfs -o mode=1777 tmpfs "$R/dev/shm" || fail "mount tmpfs on /dev/shm"
mount -t devpts devpts "$R/dev/pts" || fail "mount devpts"
mount -t tmpfs -o mode=1777 tmpfs "$R/tmp" || fail "mount tmpfs on /tmp"
mount -t tmpfs -o mode=755 tmpfs "$R/run" || fail "mount tmpfs on /run"
mkdir -p "$R/run/vcan-vm"
mount -o bind /ctl "$R/run/vcan-vm" || fail "bind the control share into the chroot"
mkdir -p "$R/run/vcan-vm-state"
mount -t 9p -o "$P9,cache=none" state "$R/run/vcan-vm-state" || fail "mount 9p share state (guest caches)"
# The working tree last: it may live under /tmp or /run (a CI clone), which the tmpfs mounts above
# would otherwise hide; its mount point then has to be made in that tmpfs.
mkdir -p "$R$SHARE_DIR" 2>/dev/null || true
mount -t 9p -o "$P9,cache=loose" share "$R$SHARE_DIR" \
    || fail "mount 9p share for $SHARE_DIR (writable)"

chroot "$R" /bin/sh /run/vcan-vm/setup.sh > /ctl/setup.log 2>&1 \
    || fail "setting up vcan0 inside the chroot: $(tail -n 3 /ctl/setup.log | tr '\n' ' ')"
say "ready"

chroot "$R" /bin/sh /run/vcan-vm/job.sh
say "exit $(cat /ctl/rc 2>/dev/null || echo missing)"
sync
poweroff -f
