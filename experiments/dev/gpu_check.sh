#!/usr/bin/env bash
# A short check of physim on an NVIDIA GPU: install the CUDA build of JAX, show the devices,
# time the physics (experiments.benchmark, small settings) and train a fast-preset agent for
# a few dozen episodes. Run from anywhere; it works in the repository root.
#
#     bash experiments/dev/gpu_check.sh            # outputs under $OUT, else ./gpu_check_out
#     OUT=/some/dir EPISODES=40 bash experiments/dev/gpu_check.sh
#
# Needs: an NVIDIA driver (nvidia-smi), python3 >= 3.11 and a reachable pip registry (the
# CUDA wheels are large: a few GB on the first install). Nothing else is downloaded.
# Python: $PYTHON if set, else the repository's .venv/bin/python if it exists, else a new
# venv .venv-gpu with the project installed (pip install -e . box2d).
# JAX: jax[cuda12] pinned to the installed jax version (so flax / brax / orbax keep the JAX
# they were installed with); if no CUDA wheel exists for that version, `pip install -U
# "jax[cuda12]"` (the newest). Set SKIP_INSTALL=1 to use the Python's JAX as it is.
# Settings: EPISODES (80), BENCH_EPISODES ("1 8 32"), BENCH_REPEATS (3), STEP_TIMEOUT
# (seconds per step, 900), TRAIN_EXTRA (more experiments.train arguments). A dry run of the
# script's steps without a GPU: ALLOW_CPU=1 SKIP_INSTALL=1 BENCH_EPISODES=1 EPISODES=4
# TRAIN_EXTRA="--hypotheses small:4x4 --frames 10 --chunk-episodes 2". Exit status: 0 all steps passed, 1 a step failed or JAX sees no
# GPU. Writes: nvidia-smi.txt, pip.log, devices.json, benchmark.json, train.json (the CLI's
# summary), gpu_run/ (config, metrics, checkpoint), and summary.txt.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
OUT="${OUT:-$ROOT/gpu_check_out}"
mkdir -p "$OUT"
EPISODES="${EPISODES:-80}"
BENCH_EPISODES="${BENCH_EPISODES:-1 8 32}"
BENCH_REPEATS="${BENCH_REPEATS:-3}"
STEP_TIMEOUT="${STEP_TIMEOUT:-900}"
STATUS=0
log() { echo "[gpu_check $(date +%H:%M:%S)] $*" | tee -a "$OUT/summary.txt"; }

step() {  # step NAME OUTFILE CMD...: run with a timeout, stdout to OUTFILE, note the result
  local name="$1" out="$2"; shift 2
  local t0=$SECONDS
  timeout "$STEP_TIMEOUT" "$@" > "$out" 2> "$OUT/$name.stderr"
  local rc=$?
  log "$name: rc=$rc in $((SECONDS - t0)) s (stdout: $(basename "$out"))"
  if [ $rc -ne 0 ]; then STATUS=1; tail -n 20 "$OUT/$name.stderr"; fi
  return $rc
}

log "repository $ROOT, outputs in $OUT"
if command -v nvidia-smi > /dev/null; then
  nvidia-smi > "$OUT/nvidia-smi.txt" 2>&1; head -n 15 "$OUT/nvidia-smi.txt"
else
  log "nvidia-smi not found: is this an NVIDIA GPU machine?"
fi

# --- Python -----------------------------------------------------------------------------------
if [ -n "${PYTHON:-}" ]; then
  PY="$PYTHON"
elif [ -x "$ROOT/.venv/bin/python" ]; then
  PY="$ROOT/.venv/bin/python"
else
  log "no .venv: creating .venv-gpu and installing the project"
  python3 -m venv "$ROOT/.venv-gpu" || { log "python3 -m venv failed"; exit 1; }
  PY="$ROOT/.venv-gpu/bin/python"
  "$PY" -m pip install -q -U pip >> "$OUT/pip.log" 2>&1
  "$PY" -m pip install -e "$ROOT" box2d >> "$OUT/pip.log" 2>&1 \
    || { log "pip install -e . failed (see pip.log)"; exit 1; }
fi
log "python: $PY"

# --- the CUDA build of JAX --------------------------------------------------------------------
if [ "${SKIP_INSTALL:-0}" != "1" ]; then
  JAX_VERSION="$("$PY" -c 'import jax; print(jax.__version__)' 2>/dev/null)"
  log "installing jax[cuda12] (installed jax: ${JAX_VERSION:-none})"
  if [ -z "$JAX_VERSION" ] || ! "$PY" -m pip install "jax[cuda12]==$JAX_VERSION" \
      >> "$OUT/pip.log" 2>&1; then
    log "no jax[cuda12]==${JAX_VERSION:-?}: pip install -U jax[cuda12]"
    "$PY" -m pip install -U "jax[cuda12]" >> "$OUT/pip.log" 2>&1 \
      || { log "pip install jax[cuda12] failed (see pip.log)"; exit 1; }
  fi
fi

# --- devices ----------------------------------------------------------------------------------
step devices "$OUT/devices.json" "$PY" -c '
import json, jax
devs = jax.devices()
print(json.dumps(dict(jax=jax.__version__, backend=jax.default_backend(),
                      devices=[str(d) for d in devs], kinds=[d.device_kind for d in devs],
                      local_device_count=jax.local_device_count(),
                      process_count=jax.process_count())))
'
cat "$OUT/devices.json"
if ! "$PY" -c 'import jax, sys; sys.exit(jax.default_backend() != "gpu")' 2>/dev/null; then
  log "JAX does not see a GPU (backend: $("$PY" -c 'import jax; print(jax.default_backend())' 2>/dev/null))"
  if [ "${ALLOW_CPU:-0}" != "1" ]; then log "stopping (ALLOW_CPU=1 goes on)"; exit 1; fi
  STATUS=1
fi

# --- physics throughput (world-steps/s; --host-devices 0: forced host devices are a CPU
# setting, the GPU run uses the GPU(s) JAX sees) ------------------------------------------------
# shellcheck disable=SC2086
step benchmark "$OUT/benchmark.json" "$PY" -m experiments.benchmark \
  --episodes $BENCH_EPISODES --repeats "$BENCH_REPEATS" --box2d-rollouts 50 --host-devices 0
tail -n 1 "$OUT/benchmark.json"

# --- a short training run (fast preset: 8 parallel episodes, split over the GPUs when their
# number divides 8) ----------------------------------------------------------------------------
rm -rf "$OUT/gpu_run"
# shellcheck disable=SC2086
step train "$OUT/train.json" "$PY" -m experiments.train --task mass --model rqn --preset fast \
  --episodes "$EPISODES" --out "$OUT/gpu_run" --no-progress ${TRAIN_EXTRA:-}
tail -n 1 "$OUT/train.json"
if [ -f "$OUT/gpu_run/metrics.jsonl" ]; then
  log "metrics: $(wc -l < "$OUT/gpu_run/metrics.jsonl") episodes in gpu_run/metrics.jsonl"
fi

log "done: status $STATUS"
exit $STATUS
