#!/usr/bin/env bash
# Regenerates every figure of BENCHMARKS.md in one run: builds the release binaries, runs the divan
# micro-benchmarks, the Python peers (RotorPy, pymavlink) in a pinned venv, and every end-to-end loop mode
# of `hil-bench-loops`, then writes target/bench/<time>/results.{jsonl,md} and replaces the generated block
# of BENCHMARKS.md with the new tables. About 10 minutes on the 2-core reference machine.
#
# Usage: scripts/bench.sh [--quick] [--rt-seconds S] [--repeats N] [--no-doc] [--no-build]
#   --quick         short windows and fewer repeats (≈ 2 min); implies --no-doc
#   --rt-seconds S  duration of each real-time jitter run (default 60)
#   --repeats N     repeats of each loop figure (default 3)
#   --no-doc        leave BENCHMARKS.md alone (results only under target/bench/)
#   --no-build      use the binaries already in target/release
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

rt_seconds=60
repeats=3
window=4
floor_seconds=3
inproc_seeds=5
memory_sim=600
update_doc=1
build=1
while [[ $# -gt 0 ]]; do
    case "$1" in
        --quick) rt_seconds=10; repeats=1; window=2; floor_seconds=1; inproc_seeds=2; memory_sim=120; update_doc=0 ;;
        --rt-seconds) rt_seconds="$2"; shift ;;
        --repeats) repeats="$2"; shift ;;
        --no-doc) update_doc=0 ;;
        --no-build) build=0 ;;
        -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
        *) echo "bench.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done

for tool in taskset python3; do
    command -v "$tool" >/dev/null || { echo "bench.sh: $tool is required" >&2; exit 1; }
done

# --- pinned Python peers ---------------------------------------------------------------------------------
venv="$root/target/bench/venv"
requirements="$root/scripts/bench-requirements.txt"
want="$(sha256sum "$requirements" | cut -d' ' -f1)"
if [[ ! -x "$venv/bin/python" || "$(cat "$venv/.requirements.sha256" 2>/dev/null)" != "$want" ]]; then
    echo "bench.sh: installing the Python peers into $venv"
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$requirements"
    echo "$want" > "$venv/.requirements.sha256"
fi
py="$venv/bin/python"

# --- build -----------------------------------------------------------------------------------------------
if [[ $build == 1 ]]; then
    cargo build --release -p hil-server -p firmware -p benchmarks
    cargo bench -p benchmarks --no-run
fi
loops="$root/target/release/hil-bench-loops"

out="$root/target/bench/$(date -u +%Y%m%dT%H%M%SZ)"
logs="$out/logs"
mkdir -p "$logs"
results="$out/results.jsonl"
: > "$results"
started=$(date +%s)

note() { # step name → a load record (load averages, and the CPU counters for the host's steal), then the banner
    printf '{"figure":"load","step":"%s","uptime":"%s","cpu":"%s"}\n' "$1" "$(uptime | sed 's/^ *//')" \
        "$(head -1 /proc/stat)" >> "$results"
    echo "== $1 ($(uptime | sed 's/.*load average/load average/'))" >&2
}
run_loops() { # a failing mode is recorded and the run goes on
    if ! "$loops" --out "$logs" "$@" >> "$results"; then
        printf '{"figure":"error","args":"%s"}\n' "$*" >> "$results"
        echo "bench.sh: FAILED: hil-bench-loops $* (see $logs)" >&2
    fi
}

{
    printf '{"figure":"machine","nproc":%s,' "$(nproc)"
    printf '"cpu":"%s",' "$(lscpu | sed -n 's/^Model name: *//p' | head -1)"
    printf '"kernel":"%s","rustc":"%s",' "$(uname -r)" "$(rustc --version)"
    printf '"date":"%s","git":"%s",' "$(date -u +%FT%TZ)" "$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
    printf '"dirty":%s,"quick":%s}\n' "$([[ -n "$(git status --porcelain 2>/dev/null)" ]] && echo true || echo false)" \
        "$([[ $update_doc == 0 && $repeats == 1 ]] && echo true || echo false)"
} >> "$results"

# --- 1, 2: micro-benchmarks against their peers, same run -------------------------------------------------
note "divan: physics and codec"
cargo bench -p benchmarks --bench physics --bench codec 2>/dev/null | tee "$out/divan.txt" >&2
note "RotorPy Multirotor.step"
"$py" benchmarks/python/rotorpy_step.py --steps 1000 --repeats 5 >> "$results"
note "pymavlink HIL_SENSOR encode+decode"
"$py" benchmarks/python/pymavlink_codec.py --iterations 50000 --repeats 5 >> "$results"

# --- 3: lockstep loops against the ping-pong floor, per socket kind and core placement --------------------
for placement in same cross; do
    for socket in udp tcp; do
        note "floor $socket $placement"
        run_loops floor --socket "$socket" --placement "$placement" --seconds "$floor_seconds" --repeats "$repeats"
        for firmware in echo reference; do
            note "lockstep $socket $firmware $placement"
            run_loops lockstep --socket "$socket" --firmware "$firmware" --placement "$placement" \
                --seconds "$window" --repeats "$repeats"
        done
    done
done

# --- 4: in-process link ------------------------------------------------------------------------------------
note "in-process flights"
run_loops inprocess --sim-seconds 120 --seeds "$inproc_seeds" --parallel 2

# --- 5: real time --------------------------------------------------------------------------------------------
for hz in 250 1000; do
    note "real time $hz Hz"
    run_loops realtime --imu-hz "$hz" --seconds "$rt_seconds" --placement cross
done

# --- 6, 7, 8 --------------------------------------------------------------------------------------------------
note "serial budget"
run_loops budget --baud 921600 --sim-seconds 60
note "recording cost"
run_loops recording --placement cross --seconds "$window" --repeats "$repeats" --sim-seconds 120
note "memory"
run_loops memory --sim-seconds "$memory_sim"

note "end"
elapsed=$(( $(date +%s) - started ))
printf '{"figure":"elapsed","seconds":%s}\n' "$elapsed" >> "$results"
doc_args=()
[[ $update_doc == 1 ]] && doc_args=(--update "$root/BENCHMARKS.md")
"$py" benchmarks/python/report.py "$out" "${doc_args[@]}"
echo "bench.sh: done in ${elapsed} s; results in $out/results.md" >&2
