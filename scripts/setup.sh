#!/usr/bin/env bash
# One idempotent set-up for a fresh machine of this kind: Debian packages, then the repo's .venv.
# Fast when everything is present: it checks dpkg status and a stamp before doing any work.
set -euo pipefail
cd "$(dirname "$0")/.."

DEBS=(
  build-essential pkg-config
  gcc-arm-none-eabi libnewlib-arm-none-eabi binutils-arm-none-eabi   # Cortex-M4 cross build
  qemu-system-arm                                                     # run the M4 image, count instructions
  qemu-system-x86                                                     # vcan VM for SocketCAN tests
  busybox-static                                                      # the VM's initramfs
  libcmocka-dev                                                       # C unit tests
  clang-14 libclang-rt-14-dev llvm-14                                 # libFuzzer + sanitizers
  liblcm-dev liblcm-bin libglib2.0-dev                                # LCM for C
  chromium                                                            # the report test renders the HTML report headless
)

missing=()
for p in "${DEBS[@]}"; do
  [[ "$p" == \#* ]] && continue
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if ((${#missing[@]})); then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO apt-get -o DPkg::Lock::Timeout=600 update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get -o DPkg::Lock::Timeout=600 install -y -qq \
    --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
stamp=.venv/.tauctl-stamp
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [[ ! -x .venv/bin/python ]] || [[ "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
  echo "setup: creating .venv with the Python dependencies from pyproject.toml"
  [[ -x .venv/bin/python ]] || "$PY" -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e '.[dev]'
  echo "$want" > "$stamp"
fi
