#!/bin/busybox sh
# /init of the vcan test VM (tools/vcan-vm/vm.py): load the CAN and 9p modules, create vcan0,
# mount the host root read-only and the results share, chroot into the repository and run
# $tauvm_out/cmd.sh there. Output and exit status go to $tauvm_out/{guest.log,rc}.
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev

die() {
    echo "vcan-vm init: $*" > /dev/ttyS0
    poweroff -f
}

for m in $(cat /mods/order.txt); do
    insmod "/mods/$m.ko" || die "insmod $m failed"
done
ip link set lo up
ip link add dev vcan0 type vcan || die "cannot create vcan0"
ip link set vcan0 up || die "cannot bring vcan0 up"

o9p="trans=virtio,version=9p2000.L,msize=262144"
ocache=",cache=loose"
mount -t 9p -o "$o9p,ro$ocache" hostroot /host || die "cannot mount the host root"
mount -t proc proc /host/proc
mount -t sysfs sysfs /host/sys
mount -t devtmpfs devtmpfs /host/dev
# A scratch tmpfs on /tmp would hide a checkout (and the results share) that lives under /tmp,
# as a CI clone may; then the guest writes its scratch files to /dev/shm only (TMPDIR below).
under_tmp=no
case "$tauvm_root/" in /tmp/*) under_tmp=yes ;; esac
case "$tauvm_out/" in /tmp/*) under_tmp=yes ;; esac
[ "$under_tmp" = no ] && mount -t tmpfs tmpfs /host/tmp
mount -t tmpfs tmpfs /host/run 2>/dev/null
mkdir -p /host/dev/shm && mount -t tmpfs tmpfs /host/dev/shm
# Mounted last, so that no tmpfs above can cover it.
mount -t 9p -o "$o9p" out "/host$tauvm_out" || die "cannot mount the results share"

cut -d' ' -f1 /proc/uptime > "/host$tauvm_out/boot_s"
chroot /host /usr/bin/env -i PATH=/usr/local/bin:/usr/bin:/bin HOME=/dev/shm TMPDIR=/dev/shm LANG=C.UTF-8 \
    PYTHONDONTWRITEBYTECODE=1 TAUCTL_VCAN=vcan0 /bin/sh "$tauvm_out/cmd.sh" \
    > "/host$tauvm_out/guest.log" 2>&1
echo $? > "/host$tauvm_out/rc"
cut -d' ' -f1 /proc/uptime > "/host$tauvm_out/end_s"
sync
umount "/host$tauvm_out"
poweroff -f
