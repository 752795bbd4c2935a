#!/usr/bin/env bash
# The live Foxglove view's cost to the loop, and the recording's, in the same run (BENCHMARKS.md, Foxglove):
# hil-server (core 0) and hil-firmware (core 1) in lockstep over UDP loopback at --speed max, the vehicle on
# the ground, disarmed (the firmware answers every HIL_SENSOR all the same), for WINDOW wall seconds per run,
# the configurations alternating, REPEATS times:
#   none            no recording, no live view
#   record          --record run.mcap
#   live            --foxglove, no viewer
#   live+viewer     --foxglove, tests/python/foxglove_client.py watching every channel (decoding /tf, /scene)
#   live+stalled    --foxglove, a viewer that subscribes to every channel and never reads
#   record+live+viewer
# Loop rate = the server's cycles / its wall time (exit summary, --summary-json); its CPU from /proc.
# Usage: scripts/bench-foxglove.sh [--window S] [--repeats N] [--no-build]; prints a Markdown table.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
window=10
repeats=3
build=1
while [[ $# -gt 0 ]]; do
    case "$1" in
        --window) window="$2"; shift ;;
        --repeats) repeats="$2"; shift ;;
        --no-build) build=0 ;;
        -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
        *) echo "bench-foxglove.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done
if [[ $build == 1 ]]; then
    cargo build --release -p hil-server -p firmware
fi
scripts/python-env.sh >/dev/null
py="$root/.venv/bin/python"
bin="$root/target/release"
out="$root/target/bench/foxglove-$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$out"

free_port() { "$py" -c 'import socket,sys; s=socket.socket(socket.AF_INET, getattr(socket, sys.argv[1])); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])' "$1"; }

# run NAME: one window of configuration NAME; appends a JSON line to $out/results.jsonl.
run() {
    local name="$1" fw_port gcs_port live_port dir args=() viewer_pid="" server_pid firmware_pid
    fw_port="$(free_port SOCK_DGRAM)"; gcs_port="$(free_port SOCK_DGRAM)"; live_port="$(free_port SOCK_STREAM)"
    dir="$out/$name-$RANDOM"; mkdir -p "$dir"
    args=(--airframe fixtures/airframes/iris-x.toml --firmware "udpin:127.0.0.1:$fw_port"
          --gcs "udpout:127.0.0.1:$gcs_port" --speed max --summary-json "$dir/summary.json")
    [[ $name == *record* ]] && args+=(--record "$dir/run.mcap")
    [[ $name == *live* ]] && args+=(--foxglove "127.0.0.1:$live_port")
    taskset -c 0 "$bin/hil-server" "${args[@]}" >"$dir/server.stdout" 2>"$dir/server.stderr" &
    server_pid=$!
    taskset -c 1 "$bin/hil-firmware" --airframe fixtures/airframes/iris-x.toml --sim "udpout:127.0.0.1:$fw_port" \
        --gcs none >"$dir/firmware.stdout" 2>"$dir/firmware.stderr" &
    firmware_pid=$!
    case "$name" in
        *viewer*) "$py" tests/python/foxglove_client.py watch --url "ws://127.0.0.1:$live_port" \
                      --until-altitude-m 1e9 --give-up-s "$((window - 1))" >"$dir/viewer.stdout" 2>&1 & viewer_pid=$! ;;
        *stalled*) "$py" tests/python/foxglove_client.py stall --url "ws://127.0.0.1:$live_port" \
                      --stall-s "$((window + 30))" >"$dir/viewer.stdout" 2>&1 & viewer_pid=$! ;;
    esac
    sleep "$window"
    if [[ -n $viewer_pid && $name == *viewer* ]]; then wait "$viewer_pid" 2>/dev/null || true; viewer_pid=""; fi
    local cpu_ticks
    cpu_ticks="$(awk '{print $14 + $15}' "/proc/$server_pid/stat")"
    kill -INT "$server_pid"; wait "$server_pid" || true
    kill "$firmware_pid"; wait "$firmware_pid" 2>/dev/null || true
    if [[ -n $viewer_pid ]]; then kill "$viewer_pid" 2>/dev/null || true; wait "$viewer_pid" 2>/dev/null || true; fi
    "$py" - "$name" "$dir" "$cpu_ticks" "$(getconf CLK_TCK)" "$(cut -d' ' -f1-3 /proc/loadavg)" >>"$out/results.jsonl" <<'EOF'
import json, os, sys
name, d, ticks, hz, load = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
s = json.load(open(os.path.join(d, "summary.json")))
viewer = {}
path = os.path.join(d, "viewer.stdout")
if os.path.exists(path):
    lines = [l for l in open(path) if l.startswith("RESULT ")]
    if lines:
        viewer = json.loads(lines[-1][7:])
record = s.get("record") or {}
print(json.dumps({
    "config": name, "cycles": s["cycles"], "wall_s": s["wall_time_s"], "sim_s": s["sim_time_s"],
    "cycles_per_s": s["cycles"] / s["wall_time_s"], "server_cpu_pct": 100.0 * ticks / hz / s["wall_time_s"],
    "mcap_bytes": record.get("bytes", 0), "dropped": record.get("dropped", 0),
    "viewer_counts": viewer.get("counts"), "viewer_cpu_s": viewer.get("cpu_s"), "load": load,
}))
EOF
}

configs=(none record live live+viewer live+stalled record+live+viewer)
for ((r = 1; r <= repeats; r++)); do
    for c in "${configs[@]}"; do
        echo "bench-foxglove: repeat $r, $c" >&2
        run "$c"
    done
done

"$py" - "$out/results.jsonl" "${configs[@]}" <<'EOF'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
configs = sys.argv[2:]
base = statistics.median(r["cycles_per_s"] for r in rows if r["config"] == "none")
print("| configuration | cycles/s, median (range, n) | vs none | server CPU % | MCAP MiB per 10 s wall | viewer messages/s (its CPU %) | load (1, 5, 15 min), last run |")
print("|---|---|---|---|---|---|---|")
for c in configs:
    rs = [r for r in rows if r["config"] == c]
    rates = [r["cycles_per_s"] for r in rs]
    med = statistics.median(rates)
    cpu = statistics.median(r["server_cpu_pct"] for r in rs)
    mib = statistics.median(r["mcap_bytes"] / r["wall_s"] * 10 / 2**20 for r in rs)
    msgs = [sum((r["viewer_counts"] or {}).values()) / r["wall_s"] for r in rs if r["viewer_counts"]]
    cpus = [100 * r["viewer_cpu_s"] / (r["wall_s"] - 1) for r in rs if r["viewer_counts"] and r["viewer_cpu_s"]]
    viewer = f"{statistics.median(msgs):,.0f} ({statistics.median(cpus):.0f} %)" if msgs else ""
    spread = f"{min(rates):,.0f}–{max(rates):,.0f}, n={len(rs)}"
    print(f"| {c} | {med:,.0f} ({spread}) | {100 * (med / base - 1):+.1f} % | {cpu:.0f} | {mib:.1f} | {viewer} "
          f"| {rs[-1]['load']} |")
EOF
echo "bench-foxglove: raw results in ${out#"$root"/}/results.jsonl" >&2
