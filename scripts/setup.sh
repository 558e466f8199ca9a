#!/usr/bin/env bash
# Idempotent set-up for failbench: Debian packages, the project virtualenv at .venv,
# the pinned Python dependencies and an editable install of failbench itself.
# A second run checks versions and a stamp file and reinstalls nothing.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
VENV=.venv
STAMP=$VENV/.failbench-setup-stamp
PIP_LOG=.cache/setup-pip.log
MESA_MIN_MAJOR=25

log() { printf '[setup] %s\n' "$*"; }

mesa_major() {
    dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed -E 's/^([0-9]+:)?([0-9]+).*/\2/' || true
}

mesa_ok() {
    local major
    major=$(mesa_major)
    [[ -n "$major" && "$major" -ge $MESA_MIN_MAJOR ]] && dpkg-query -W libvulkan1 >/dev/null 2>&1
}

egl_ok() {
    # MuJoCo (the ALOHA tasks) renders headless with MUJOCO_GL=egl through Mesa's EGL.
    dpkg-query -W libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null 2>&1
}

ensure_apt_packages() {
    if mesa_ok && egl_ok && command -v chromium >/dev/null; then
        return
    fi
    if [[ $(id -u) -ne 0 ]]; then
        echo "[setup] error: needs Mesa >= $MESA_MIN_MAJOR lavapipe (mesa-vulkan-drivers from bookworm-backports), Mesa's EGL (libegl1 libegl-mesa0 libgl1-mesa-dri, for MuJoCo) and Debian's chromium (headless checks of the published HTML); this user cannot run apt-get, so install them as root." >&2
        exit 1
    fi
    local source=/etc/apt/sources.list.d/debian.sources
    if [[ -f $source ]] && ! grep -q 'bookworm-backports' "$source"; then
        # Add the suite to the machine's existing Debian source rather than naming a mirror here.
        sed -i -E '0,/^Suites:.*bookworm-updates/s//& bookworm-backports/' "$source"
    fi
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    if ! mesa_ok; then
        log "installing Mesa lavapipe (Vulkan on the CPU, needed by SAPIEN) from bookworm-backports"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
        if ! mesa_ok; then
            echo "[setup] error: mesa-vulkan-drivers is at major version '$(mesa_major)', need >= $MESA_MIN_MAJOR" >&2
            exit 1
        fi
    fi
    if ! egl_ok; then
        log "installing Mesa's EGL (headless MuJoCo rendering for the ALOHA tasks)"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
    fi
    if ! command -v chromium >/dev/null; then
        log "installing chromium (headless checks of published leaderboards)"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    fi
}

ensure_venv() {
    if [[ ! -x $VENV/bin/python ]]; then
        log "creating $VENV"
        "$PYTHON" -m venv "$VENV"
    fi
    local wanted
    wanted=$(cat requirements.lock requirements-nodeps.lock pyproject.toml | sha256sum | cut -d' ' -f1)
    if [[ -f $STAMP && $(cat "$STAMP") == "$wanted" ]]; then
        return
    fi
    log "installing pinned dependencies into $VENV (first run: several minutes; log: $PIP_LOG)"
    mkdir -p "$(dirname "$PIP_LOG")"
    # requirements-nodeps.lock: packages whose declared pins conflict with the lock (metaworld asks for
    # mujoco==3.3.0; gym-aloha and dm_control need the locked 3.8.1). They go in without their dependencies,
    # which the lock already holds; tests/test_envs_metaworld.py fails if the combination stops working.
    if ! { "$VENV/bin/python" -m pip install --disable-pip-version-check -r requirements.lock &&
           "$VENV/bin/python" -m pip install --disable-pip-version-check --no-deps -r requirements-nodeps.lock &&
           "$VENV/bin/python" -m pip install --disable-pip-version-check --no-deps --no-build-isolation -e .
         } >"$PIP_LOG" 2>&1; then
        tail -n 40 "$PIP_LOG" >&2
        echo "[setup] error: pip failed; full log in $PIP_LOG" >&2
        exit 1
    fi
    echo "$wanted" > "$STAMP"
}

ensure_apt_packages
ensure_venv
mkdir -p .cache/huggingface
