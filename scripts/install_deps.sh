#!/usr/bin/env bash
# Installs every build and run dependency of criticvla from Debian 12's packages.
# Idempotent: packages already present are skipped, so a second run costs a few seconds.
set -euo pipefail

PKGS=(
  chromium
  build-essential cmake ninja-build pkg-config git
  sumo sumo-tools
  libbox2d-dev
  libzmq3-dev cppzmq-dev
  libeigen3-dev
  libopencv-dev
  libfmt-dev libsqlite3-dev nlohmann-json3-dev libcli11-dev libtomlplusplus-dev
  libtorch-dev libopenblas0
  libhdf5-dev
  libboost-dev libmsgpack-cxx-dev
  python3-websockets python3-msgpack python3-numpy python3-torch
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  sqlite3
  slurm-wlm slurmctld slurmd slurm-client munge
  python3 python3-scipy  # tests/results/b2d_tools_check.py (Bench2Drive rules)
)
# kubectl for the offline check of `campaign k8s` (tests/slurm): Debian's kubernetes-client, unless a
# kubectl is installed already (another package's kubectl would conflict with it).
command -v kubectl >/dev/null 2>&1 || PKGS+=(kubernetes-client)

missing=()
for p in "${PKGS[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "install_deps: missing packages (${missing[*]}); run as root" >&2
    exit 1
  fi
  echo "install_deps: installing ${#missing[@]} packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq || apt-get update
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "install_deps: all ${#PKGS[@]} packages present"
fi
