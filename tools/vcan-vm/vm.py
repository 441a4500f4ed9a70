"""Run a command inside a tiny x86-64 VM that has real SocketCAN (vcan0), for `make test-can`.

    vm.py [--timeout S] [--keep] -- COMMAND [ARG...]

The host kernel of these machines has no AF_CAN and no vcan, so the test boots one that has:

  * kernel and modules from a Debian ``linux-image-6.1.0-<n>-amd64`` package, fetched once with
    ``apt-get download`` into build/vm/ and unpacked with ``dpkg-deb -x`` (cached: later runs
    reuse build/vm/kernel/);
  * an initramfs of busybox-static, the modules (load order from their ``depends=`` tags: the
    virtio/9p stack, then can, can-raw, can-dev, vcan) and /init (tools/vcan-vm/init.sh);
  * ``qemu-system-x86_64 -accel tcg`` (this host's /dev/kvm cannot run a stock guest kernel);
  * the host root shared read-only over 9p (the guest chroots into it, so it runs the very
    binaries and .venv of this checkout), plus one writable 9p share for the results.

/init creates vcan0, chroots into the host root at this repository and runs COMMAND there;
its output and exit status come back through the writable share. This script prints the
output and exits with COMMAND's status; 77 (and a SKIP line with the reason) when qemu cannot
run here; 124 when the VM did not finish within --timeout.
"""

from __future__ import annotations

import argparse
import gzip
import io
import re
import shlex
import shutil
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
VM_DIR = ROOT / "build" / "vm"
KERNEL_DIR = VM_DIR / "kernel"
HERE = Path(__file__).resolve().parent
QEMU = "qemu-system-x86_64"
BUSYBOX = "/bin/busybox"
SKIP = 77

# Modules the guest needs; their dependencies are added from the modules' own depends= tags.
WANTED = ["9p", "9pnet_virtio", "virtio_pci", "can", "can-raw", "can-dev", "vcan"]


def log(msg: str) -> None:
    print(f"vcan-vm: {msg}", flush=True)


def skip(reason: str) -> int:
    print(f"SKIP: test-can: {reason}", flush=True)
    return SKIP


# --------------------------------------------------------------------------- kernel


def _kernel_package() -> str:
    """The linux-image-6.1.0-<n>-amd64 package the linux-image-amd64 metapackage points at."""
    out = subprocess.run(["apt-cache", "depends", "linux-image-amd64"], capture_output=True,
                         text=True, check=False).stdout
    m = re.search(r"Depends:\s*(linux-image-6\.1\.0-\d+-amd64)\b", out)
    if m:
        return m.group(1)
    out = subprocess.run(["apt-cache", "search", "--names-only",
                          r"^linux-image-6\.1\.0-[0-9]+-amd64$"],
                         capture_output=True, text=True, check=False).stdout
    names = sorted(re.findall(r"^(linux-image-6\.1\.0-(\d+)-amd64)\s", out, re.M),
                   key=lambda t: int(t[1]))
    if not names:
        raise RuntimeError("no linux-image-6.1.0-*-amd64 package known to apt (run apt-get update)")
    return names[-1][0]


def _module_index(moddir: Path) -> dict[str, Path]:
    return {p.name[:-3]: p for p in moddir.rglob("*.ko")}


def _depends(ko: Path) -> list[str]:
    m = re.search(rb"depends=([^\0]*)\0", ko.read_bytes())
    return [d for d in m.group(1).decode().split(",") if d] if m else []


def _load_order(index: dict[str, Path]) -> list[str]:
    order: list[str] = []

    def visit(name: str, stack: tuple[str, ...]) -> None:
        key = name if name in index else name.replace("_", "-")
        if key not in index:
            key = name.replace("-", "_")
        if key not in index:
            raise RuntimeError(f"module {name} not in the kernel package")
        if key in order:
            return
        if key in stack:
            raise RuntimeError(f"module dependency cycle at {key}")
        for dep in _depends(index[key]):
            visit(dep, stack + (key,))
        order.append(key)

    for w in WANTED:
        visit(w, ())
    return order


def ensure_kernel() -> tuple[Path, list[Path]]:
    """vmlinuz and the modules in load order, fetching and unpacking the package if needed."""
    stamp = KERNEL_DIR / "order.txt"
    if stamp.exists():
        names = stamp.read_text().split()
        mods = [KERNEL_DIR / "modules" / f"{n}.ko" for n in names]
        vmlinuz = KERNEL_DIR / "vmlinuz"
        if vmlinuz.exists() and all(m.exists() for m in mods):
            return vmlinuz, mods
    VM_DIR.mkdir(parents=True, exist_ok=True)
    debs = sorted(VM_DIR.glob("linux-image-6.1.0-*-amd64_*.deb"))
    if not debs:
        pkg = _kernel_package()
        log(f"fetching {pkg} with apt-get download (once; cached in {VM_DIR})")
        r = subprocess.run(["apt-get", "download", pkg], cwd=VM_DIR, capture_output=True, text=True)
        debs = sorted(VM_DIR.glob("linux-image-6.1.0-*-amd64_*.deb"))
        if r.returncode != 0 or not debs:
            raise RuntimeError(f"apt-get download {pkg} failed: {r.stderr.strip()[-400:]}")
    deb = debs[-1]
    log(f"unpacking {deb.name} with dpkg-deb -x")
    with tempfile.TemporaryDirectory(dir=VM_DIR) as tmp:
        subprocess.run(["dpkg-deb", "-x", str(deb), tmp], check=True)
        boot = sorted(Path(tmp, "boot").glob("vmlinuz-*"))
        moddirs = sorted(Path(tmp, "lib", "modules").glob("*"))
        if not boot or not moddirs:
            raise RuntimeError(f"{deb.name} has no boot/vmlinuz-* or lib/modules/*")
        index = _module_index(moddirs[-1])
        order = _load_order(index)
        staging = Path(tmp) / "out"
        (staging / "modules").mkdir(parents=True)
        shutil.copy2(boot[-1], staging / "vmlinuz")
        for n in order:
            shutil.copy2(index[n], staging / "modules" / f"{n}.ko")
        (staging / "order.txt").write_text("\n".join(order) + "\n")
        (staging / "release").write_text(moddirs[-1].name + "\n")
        if KERNEL_DIR.exists():
            shutil.rmtree(KERNEL_DIR)
        staging.rename(KERNEL_DIR)
    return ensure_kernel()


# --------------------------------------------------------------------------- initramfs


def _cpio_newc(entries: list[tuple[str, int, bytes]]) -> bytes:
    """A newc cpio archive of (path, mode, data) entries (directories have empty data)."""
    buf = io.BytesIO()

    def put(name: str, mode: int, data: bytes, ino: int) -> None:
        nb = name.encode() + b"\0"
        hdr = "070701" + "".join(f"{v:08x}" for v in (
            ino, mode, 0, 0, 1, 0, len(data), 0, 0, 0, 0, len(nb), 0))
        buf.write(hdr.encode() + nb)
        buf.write(b"\0" * (-(110 + len(nb)) % 4))
        buf.write(data)
        buf.write(b"\0" * (-len(data) % 4))

    for i, (name, mode, data) in enumerate(entries, start=1):
        put(name, mode, data, i)
    put("TRAILER!!!", 0, b"", 0)
    return buf.getvalue()


def build_initramfs(mods: list[Path], dest: Path) -> None:
    d = stat.S_IFDIR | 0o755
    f = stat.S_IFREG
    entries: list[tuple[str, int, bytes]] = [(n, d, b"") for n in (
        "bin", "dev", "proc", "sys", "host", "mods", "tmp")]
    entries.append(("bin/busybox", f | 0o755, Path(BUSYBOX).read_bytes()))
    entries.append(("init", f | 0o755, (HERE / "init.sh").read_bytes()))
    entries.append(("mods/order.txt", f | 0o644,
                    "".join(m.name[:-3] + "\n" for m in mods).encode()))
    for m in mods:
        entries.append((f"mods/{m.name}", f | 0o644, m.read_bytes()))
    dest.write_bytes(gzip.compress(_cpio_newc(entries), compresslevel=1))


# --------------------------------------------------------------------------- run


def qemu_usable() -> str | None:
    """None if qemu can run here, else the reason it cannot."""
    exe = shutil.which(QEMU)
    if exe is None:
        return f"{QEMU} not found (make setup installs qemu-system-x86)"
    try:
        r = subprocess.run([exe, "-accel", "help"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"{QEMU} cannot be executed: {exc}"
    if r.returncode != 0 or "tcg" not in r.stdout:
        return f"{QEMU} has no TCG accelerator: {(r.stdout + r.stderr).strip()[-200:]}"
    if not Path(BUSYBOX).exists():
        return f"{BUSYBOX} missing (make setup installs busybox-static)"
    return None


def run(command: list[str], timeout: float, keep: bool, smp: int, mem: int) -> int:
    reason = qemu_usable()
    if reason:
        return skip(reason)
    t0 = time.monotonic()
    vmlinuz, mods = ensure_kernel()
    VM_DIR.mkdir(parents=True, exist_ok=True)
    out = Path(tempfile.mkdtemp(prefix="run.", dir=VM_DIR))
    try:
        initrd = out / "initramfs.cpio.gz"
        build_initramfs(mods, initrd)
        (out / "cmd.sh").write_text(
            "#!/bin/sh\n"
            f"cd {shlex.quote(str(ROOT))} || exit 90\n"
            f"exec {' '.join(shlex.quote(c) for c in command)}\n")
        t_prep = time.monotonic() - t0
        append = (f"console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init "
                  f"tauvm_out={out} tauvm_root={ROOT}")
        argv = [
            QEMU, "-accel", "tcg", "-cpu", "max", "-smp", str(smp), "-m", str(mem),
            "-nographic", "-no-reboot", "-net", "none", "-monitor", "none",
            "-serial", f"file:{out / 'console.log'}",
            "-kernel", str(vmlinuz), "-initrd", str(initrd), "-append", append,
            "-virtfs", "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,"
                       "multidevs=remap",
            "-virtfs", f"local,path={out},mount_tag=out,security_model=none,multidevs=remap",
        ]
        t1 = time.monotonic()
        try:
            proc = subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True,
                                  text=True, timeout=timeout)
            timed_out = False
        except subprocess.TimeoutExpired:
            timed_out = True
            proc = None
        t_vm = time.monotonic() - t1
        guest_log = out / "guest.log"
        if guest_log.exists():
            sys.stdout.write(guest_log.read_text(errors="replace"))
        rc_file = out / "rc"
        boot_file = out / "boot_s"
        boot = boot_file.read_text().strip() if boot_file.exists() else "?"
        end_file = out / "end_s"
        end = end_file.read_text().strip() if end_file.exists() else "?"
        if timed_out or not rc_file.exists():
            console = (out / "console.log").read_text(errors="replace") if (
                out / "console.log").exists() else ""
            log("guest console (tail):\n" + "\n".join(console.splitlines()[-30:]))
            if proc is not None and proc.returncode != 0:
                log(f"qemu exited {proc.returncode}: {proc.stderr.strip()[-400:]}")
            log("VM timed out" if timed_out else "VM ended without a result")
            return 124 if timed_out else 1
        rc = int(rc_file.read_text().strip() or "1")
        log(f"guest exit {rc}; prepare {t_prep:.1f} s, VM {t_vm:.1f} s "
            f"(guest uptime: command start {boot} s, end {end} s)")
        return rc
    finally:
        if keep:
            log(f"kept {out}")
        else:
            shutil.rmtree(out, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=90.0, help="VM wall-clock limit [s]")
    ap.add_argument("--keep", action="store_true", help="keep build/vm/run.*/ (console log)")
    ap.add_argument("--smp", type=int, default=1,
                    help="guest CPUs (default 1: with 2 on a loaded host the guest kernel spends "
                    "most of its time in system mode; 82 s against 12 s measured here)")
    ap.add_argument("--mem", type=int, default=768, help="guest memory [MiB]")
    ap.add_argument("command", nargs=argparse.REMAINDER)
    args = ap.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        ap.error("give a command after --")
    try:
        return run(cmd, args.timeout, args.keep, args.smp, args.mem)
    except (RuntimeError, subprocess.CalledProcessError, OSError) as exc:
        log(f"error: {exc}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
