#!/usr/bin/env bash
# DynaMo on Push-T at the paper's scale on one GPU (issue 12):
#
#   bash benchmarks/paper_pusht_gpu.sh OUT [--tiny] [--time-limit SECONDS] [--compile]
#
#   1. collect 206 Push-T expert demos at 96 px with every CPU core           -> OUT/data
#   2. time a few training steps and print the expected pretraining time      (OUT/timing.json: estimate)
#   3. pretrain DynaMo, the pusht preset, 40 epochs, segments of 16 frames (each frame encoded once; 64 windows
#      a step, rounded to whole segments), bf16, channels_last, on CUDA when available, frames held on the GPU
#      when they fit; --time-limit stops it resumably after that many seconds of this stage   -> OUT/run
#   4. OUT/encoder.safetensors + OUT/encoder.json (dynamo.encoders.load_encoder(OUT) loads them),
#      OUT/log.jsonl (the training log), OUT/timing.json (images/s, wall time per stage, epochs done, device)
#
# Rerunning the same command continues: the collection resumes or is skipped, the throughput estimate is kept,
# the pretraining resumes from its last checkpoint, and a finished run is left as it is.
# --tiny: the same path in about a minute on a CPU (3 demos at 32 px, a small BatchNorm CNN, 2 epochs).
# --compile: torch.compile the encoder (pays on a GPU over a long run; the first steps compile).
# PYTHON=... picks the interpreter (default: python).
set -euo pipefail

usage() { echo "usage: paper_pusht_gpu.sh OUT [--tiny] [--time-limit SECONDS] [--compile]" >&2; exit 2; }
fail() { echo "paper_pusht_gpu.sh: error: $*" >&2; exit 2; }

[ $# -ge 1 ] || usage
case $1 in -h|--help) sed -n 2,18p "$0" | sed 's/^# \{0,1\}//'; exit 0;; -*) usage;; esac
OUT=$1; shift
TINY=0; LIMIT=""; COMPILE=false
while [ $# -gt 0 ]; do
  case $1 in
    --tiny) TINY=1 ;;
    --time-limit) [ $# -ge 2 ] || fail "--time-limit needs SECONDS"; LIMIT=$2; shift ;;
    --compile) COMPILE=true ;;
    *) fail "unknown argument '$1'" ;;
  esac
  shift
done
if [ -n "$LIMIT" ] && ! [[ $LIMIT =~ ^[0-9]+([.][0-9]*)?$ ]]; then
  fail "--time-limit needs a number of seconds >= 0, got '$LIMIT'"
fi
PY=${PYTHON:-python}
export PYTHONUNBUFFERED=1   # live output through tee
mkdir -p "$OUT"
TIMING=$OUT/timing.json

if [ "$TINY" = 1 ]; then
  EPISODES=3; SIZE=32; EPOCHS=2; EST_STEPS=3; PROGRESS=--no-progress
  MODEL=(--arch small_cnn --set 'arch_kwargs={"embed_dim": 32, "width": 8, "norm": "batch"}' --set log_every=1)
else
  EPISODES=206; SIZE=96; EPOCHS=40; EST_STEPS=20; PROGRESS=""
  MODEL=()
fi
TRAIN=(--data "$OUT/data" --preset pusht --method dynamo --epochs "$EPOCHS" "${MODEL[@]}" --set segment_len=16
       --set channels_last=true --set bf16=auto --set "compile=$COMPILE" --out "$OUT/run")

now() { date +%s.%N; }

# record STAGE T0 [JSON_FILE]: add this stage's wall time (and the last JSON line of JSON_FILE) to OUT/timing.json
record() {
  "$PY" - "$TIMING" "$1" "$2" "$(now)" "${3:-}" <<'EOF'
import json, os, sys
path, stage, t0, t1, src = sys.argv[1:]
t = json.load(open(path)) if os.path.isfile(path) else {"stages": {}}
st = t["stages"].setdefault(stage, {"seconds": 0.0, "runs": 0})
st["seconds"] += float(t1) - float(t0)
st["runs"] += 1
if src:
    lines = [l for l in open(src).read().splitlines() if l.startswith("{")]
    res = json.loads(lines[-1]) if lines else {}
    res.pop("runs", None)
    res["stage_seconds"] = res.pop("seconds", None)   # the verb's own count; "seconds" is this stage's wall time
    if stage == "pretrain":   # accumulate the training loop's images and seconds over resumed runs
        st["images"] = st.get("images", 0) + res.get("images", 0)
        st["train_seconds"] = st.get("train_seconds", 0.0) + (res["stage_seconds"] or 0.0)
        res = {k: v for k, v in res.items() if k in ("step", "total_steps", "steps_per_epoch", "epochs_done",
                                                      "finished", "device", "device_name", "bf16",
                                                      "frames_on_device", "loss", "embed_std", "embed_dir_std")}
    st.update(res)
tmp = path + ".tmp"
with open(tmp, "w") as f:
    json.dump(t, f, indent=2)
os.replace(tmp, path)
EOF
}

# summary EPOCHS TINY: the top-level fields of OUT/timing.json, and one line on stdout
summary() {
  "$PY" - "$TIMING" "$1" "$2" <<'EOF'
import json, os, sys
path, epochs, tiny = sys.argv[1], float(sys.argv[2]), sys.argv[3] == "1"
t = json.load(open(path))
st = t["stages"]
p, e = st.get("pretrain", {}), st.get("estimate", {})
t.update(tiny=tiny, epochs=epochs, epochs_done=p.get("epochs_done", 0.0), step=p.get("step", 0),
         total_steps=p.get("total_steps", e.get("total_steps")), finished=bool(p.get("finished", False)),
         device=p.get("device", e.get("device")), device_name=p.get("device_name", e.get("device_name")),
         images_per_s=p["images"] / p["train_seconds"] if p.get("train_seconds") else None,
         estimated_images_per_s=e.get("images_per_s"),
         wall_seconds={k: round(v["seconds"], 3) for k, v in st.items()})
tmp = path + ".tmp"
with open(tmp, "w") as f:
    json.dump(t, f, indent=2)
os.replace(tmp, path)
ips = f"{t['images_per_s']:.0f} images/s" if t["images_per_s"] else "no steps timed"
state = "finished" if t["finished"] else "unfinished: rerun the same command to continue"
print(f"{path}: {t['epochs_done']:.2f}/{epochs:g} epochs ({t['step']}/{t['total_steps']} steps) on {t['device']} "
      f"({t['device_name']}), {ips}; {state}")
EOF
}

# 1. demonstrations (resumes a killed collection; says so and returns at once when complete)
t0=$(now)
"$PY" -m dynamo collect pusht --episodes "$EPISODES" --image-size "$SIZE" --workers "$(nproc)" --out "$OUT/data" \
  --no-progress --json | tee "$OUT/.collect.out"
record collect "$t0" "$OUT/.collect.out"

if [ ! -f "$OUT/run/encoder.safetensors" ]; then
  # 2. the expected pretraining time, before starting (measured once; a rerun prints what is left)
  if ! "$PY" -c 'import json, sys; sys.exit("estimate" not in json.load(open(sys.argv[1]))["stages"])' "$TIMING"; then
    t0=$(now)
    "$PY" -m dynamo pretrain "${TRAIN[@]}" --estimate "$EST_STEPS" --json | tee "$OUT/.estimate.out"
    record estimate "$t0" "$OUT/.estimate.out"
  else
    "$PY" - "$TIMING" "$OUT/run/ckpt/LATEST" <<'EOF'
import json, os, sys
e = json.load(open(sys.argv[1]))["stages"]["estimate"]
done = json.load(open(sys.argv[2]))["step"] if os.path.isfile(sys.argv[2]) else 0
left = max(0, e["total_steps"] - done) * e["sec_per_step"]
hms = f"{left // 3600:.0f}h{left % 3600 // 60:02.0f}m{left % 60:02.0f}s"
print(f"expected: {hms} for the {e['total_steps'] - done} steps left of {e['total_steps']} "
      f"({e['sec_per_step'] * 1e3:.1f} ms/step on {e['device']}, measured before the first run)")
EOF
  fi
  # 3. pretraining: resumes from the last checkpoint (a run with none yet starts afresh: --resume never starts
  #    over); with --time-limit it stops there resumably (exit 0)
  t0=$(now)
  if [ -f "$OUT/run/ckpt/LATEST" ]; then CONTINUE=--resume; else CONTINUE=--overwrite; fi
  "$PY" -m dynamo pretrain "${TRAIN[@]}" "$CONTINUE" ${LIMIT:+--time-limit "$LIMIT"} $PROGRESS --json \
    | tee "$OUT/.pretrain.out"
  record pretrain "$t0" "$OUT/.pretrain.out"
else
  echo "$OUT/run: pretraining already finished"
fi

# 4. outputs (copied whole: a temporary name, then renamed)
for f in encoder.safetensors encoder.json log.jsonl; do
  if [ -f "$OUT/run/$f" ]; then
    cp "$OUT/run/$f" "$OUT/.$f.tmp" && mv -f "$OUT/.$f.tmp" "$OUT/$f"
  fi
done
summary "$EPOCHS" "$TINY"
