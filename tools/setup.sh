#!/usr/bin/env bash
# heli-sil set-up, idempotent: (1) .venv with the pinned requirements and the ROS-wheel fix, (2) the colcon
# workspace ros2_ws/ built from src/ and bringup/. Each stage is skipped when its inputs are unchanged
# (hash stamps in .stamps/). Nothing is written outside the repository.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMPS="$ROOT/.stamps"
PYTHON="${HELI_PYTHON:-python3.11}"   # the ROS 2 Jazzy wheels are built for CPython 3.11
mkdir -p "$STAMPS"

hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }

# ---- 1. virtual environment -------------------------------------------------------------------------
venv_hash="$(hash_of "$ROOT/requirements.txt" "$ROOT/constraints.txt" "$ROOT/tools/fix_ros_wheels.py" "$ROOT/tools/setup.sh")"
if [[ ! -x "$VENV/bin/python" || "$(cat "$STAMPS/venv" 2>/dev/null)" != "$venv_hash" ]]; then
  echo "[setup] creating/updating $VENV (pinned requirements.txt)"
  start=$SECONDS
  if [[ ! -x "$VENV/bin/python" ]]; then
    "$PYTHON" -m venv "$VENV"
  fi
  # --no-compile: pip's own byte-compile of every module of every wheel is serial (over a minute here); it is
  # done below, on every core, beside the workspace build.
  "$VENV/bin/python" -m pip install --no-input --disable-pip-version-check --no-compile -q -r "$ROOT/requirements.txt" \
    -c "$ROOT/constraints.txt" 2> >(grep -v "^WARNING: Location" >&2)
  "$VENV/bin/python" "$ROOT/tools/fix_ros_wheels.py"
  # ...and byte-compile them, once, on every core: a machine may set PYTHONDONTWRITEBYTECODE (the CI machines
  # do), and then no process writes a .pyc on import and every process compiles every module it imports from
  # source, every time (numba, scipy, rclpy: 1.3-1.8 s of each node's start-up, measured). Python reads the
  # caches whatever that variable says. Not the wheels' own test suites nor pip (nothing imports them). It runs
  # beside the workspace build (below), which leaves a core idle most of its time; the venv's stamp is written
  # once it has finished. One py3.12-only file of torch's does not compile: ignored.
  purelib="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
  "$VENV/bin/python" -m compileall -q -j 0 -x '/tests?/|/site-packages/pip/' "$purelib" > "$STAMPS/compileall.log" 2>&1 &
  compile_pid=$!
  venv_start=$start
  rm -f "$STAMPS/workspace"   # the underlay changed: rebuild the overlay
  echo "[setup] venv installed in $((SECONDS - start)) s"
fi

# ---- 2. colcon workspace ----------------------------------------------------------------------------
# Inputs that need a rebuild when they change: manifests, build files, interfaces, entry points, data.
# Python modules themselves are symlinked (--symlink-install) and need no rebuild.
ws_inputs=$(cd "$ROOT" && find src bringup \( -name package.xml -o -name setup.py -o -name setup.cfg \
  -o -name CMakeLists.txt -o -name '*.msg' -o -path '*/resource/*' -o -path '*/models/*' -o -path '*/data/*' \
  -o -path '*/scenarios/*' \) -type f | sort)
ws_hash="$( (cd "$ROOT" && echo "$ws_inputs" && cat $ws_inputs) | sha256sum | cut -d' ' -f1)"
if [[ ! -f "$ROOT/ros2_ws/install/local_setup.bash" || "$(cat "$STAMPS/workspace" 2>/dev/null)" != "$ws_hash" ]]; then
  echo "[setup] building the colcon workspace ros2_ws/"
  start=$SECONDS
  (
    cd "$ROOT/ros2_ws"
    # A file removed from src/ (e.g. a withdrawn checkpoint) leaves a dangling symlink in build/ and install/
    # that colcon's symlink-install then fails to copy: drop those first.
    find build install -xtype l -delete 2>/dev/null || true
    export PATH="$VENV/bin:$PATH"
    export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
    export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
    colcon --log-level error build --symlink-install --base-paths ../src ../bringup \
      --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VENV/bin/python" > "$ROOT/ros2_ws/build.log" 2>&1 \
      || { tail -n 60 "$ROOT/ros2_ws/build.log"; echo "[setup] colcon build failed (full log: ros2_ws/build.log)" >&2; exit 1; }
  )
  echo "$ws_hash" > "$STAMPS/workspace"
  echo "[setup] workspace built in $((SECONDS - start)) s"
fi

if [[ -n "${compile_pid:-}" ]]; then
  wait "$compile_pid" || echo "[setup] (files of the venv that do not compile: .stamps/compileall.log)"
  echo "$venv_hash" > "$STAMPS/venv"
  echo "[setup] venv ready (installed, byte-compiled) $((SECONDS - venv_start)) s after it began"
fi

# ---- 3. byte-compiled workspace sources ---------------------------------------------------------------
# As for the venv (above): with PYTHONDONTWRITEBYTECODE set, an import never writes a cache, so the sources'
# caches are written here, on every set-up (every make target): only modules changed since are compiled.
"$VENV/bin/python" -m compileall -q -j 0 "$ROOT/src" "$ROOT/bringup" "$ROOT/ros2_ws/install/heli_msgs"
