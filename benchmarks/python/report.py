"""Turns one scripts/bench.sh run (results.jsonl + divan.txt) into the figure tables of BENCHMARKS.md.

Writes <run>/results.md; with --update FILE, replaces the block between the `<!-- bench:begin -->` and
`<!-- bench:end -->` markers of FILE with the same tables.

Usage: python benchmarks/python/report.py RUN_DIR [--update BENCHMARKS.md]
"""

import argparse
import json
import re
import sys
from pathlib import Path

BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"
UNITS = {"ns": 1e-9, "µs": 1e-6, "us": 1e-6, "ms": 1e-3, "s": 1.0}


def divan(text: str) -> dict:
    """name → {fastest, slowest, median, mean} in seconds, from divan's table."""
    rows = {}
    number = r"([\d.]+)\s*(ns|µs|us|ms|s)"
    for line in text.splitlines():
        m = re.match(r"^\s*[├╰]─\s*(\S+)\s+" + r"\s*│\s*".join([number] * 4), line)
        if m:
            g = m.groups()
            values = [float(g[1 + 2 * i]) * UNITS[g[2 + 2 * i]] for i in range(4)]
            rows[g[0]] = dict(zip(["fastest", "slowest", "median", "mean"], values))
    return rows


def fmt(x: float, digits: int = 0) -> str:
    if x is None or x != x:
        return "—"
    return f"{x:,.{digits}f}"


def spread(s: dict, digits: int = 0, scale: float = 1.0) -> str:
    """`median (min–max, n=N)`."""
    if not s or s.get("median") is None:
        return "—"
    if s.get("n", 1) <= 1:
        return fmt(s["median"] * scale, digits)
    return (f"{fmt(s['median'] * scale, digits)} ({fmt(s['min'] * scale, digits)}–"
            f"{fmt(s['max'] * scale, digits)}, n={s['n']})")


def verdict(ok: bool) -> str:
    return "**met**" if ok else "**missed**"


def divan_row(label: str, b: dict, per_s: bool = False, target: str = "") -> str:
    """A table row of one divan benchmark: its median (and rate), fastest and slowest run."""
    rate = f" = {1 / b['median']:,.0f} /s" if per_s else ""
    return (f"| {label} | {b['median'] * 1e9:.0f} ns{rate} | fastest {b['fastest'] * 1e9:.0f} ns, "
            f"slowest {b['slowest'] * 1e9:.0f} ns | {target} |")


def step_loads(notes: list) -> dict:
    """Per step: its load averages and the share of CPU time the host stole from this VM until the next
    step (the `steal` column of /proc/stat; a VM whose host is busy runs slower at the same load)."""
    loads = {}
    for note, following in zip(notes, notes[1:] + [None]):
        text = note["uptime"].split("load average:")[-1].strip()
        if following and "cpu" in note and "cpu" in following:
            before = [int(v) for v in note["cpu"].split()[1:]]
            after = [int(v) for v in following["cpu"].split()[1:]]
            total = sum(after) - sum(before)
            steal = after[7] - before[7]  # user nice system idle iowait irq softirq steal ...
            if total > 0:
                text += f", host steal {100 * steal / total:.0f} %"
        loads[note["step"]] = text
    return loads


def build(run: Path) -> str:
    records = [json.loads(l) for l in (run / "results.jsonl").read_text().splitlines() if l.strip()]
    by = {}
    for r in records:
        by.setdefault(r.get("figure"), []).append(r)
    bench = divan((run / "divan.txt").read_text()) if (run / "divan.txt").exists() else {}
    machine = by.get("machine", [{}])[0]
    loads = step_loads(by.get("load", []))
    out = []
    w = out.append

    def heading(title: str) -> None:
        """A figure's `###` heading and the blank line after it."""
        w(f"### {title}")
        w("")

    def table_head(*columns: str) -> None:
        """A Markdown table's header row and the separator under it."""
        w("| " + " | ".join(columns) + " |")
        w("|" + "---|" * len(columns))

    w(f"Run `{run.name}` — {machine.get('nproc', '?')} cores, {machine.get('cpu', '?')}, kernel "
      f"{machine.get('kernel', '?')}, {machine.get('rustc', '?')}, commit {machine.get('git', '?')}"
      f"{' (uncommitted changes)' if machine.get('dirty') else ''}; total "
      f"{by.get('elapsed', [{}])[0].get('seconds', '?')} s. Load averages (1, 5, 15 min) at each step are "
      f"given with it: other builds were running on this machine unless they read below 1. The host's steal "
      f"(CPU time this VM was runnable but not run) over each step follows them; a step with steal ran slower.")
    w("")

    errors = [r["args"] for r in by.get("error", [])]
    errors += [f"lockstep {r['run']['socket']} {r['run']['firmware']} {r['run']['placement']}: {f}"
               for r in by.get("lockstep", []) for f in r.get("failures", [])]
    if errors:
        w("**Failed in this run** (the figures below leave them out):")
        w("")
        for e in errors:
            w(f"- `{e.splitlines()[0]}`")
        w("")

    # 1. physics
    heading("1. Physics: one RK4 step of the full model vs RotorPy `Multirotor.step()`")
    table_head("what", "median", "spread", "target")
    step = bench.get("rk4_step_flying")
    rotorpy = by.get("rotorpy_step", [None])[0]
    if step:
        w(divan_row("hil-bench `Vehicle::step` 1 ms, flying (divan)", step,
                    target=f"≤ 1 µs: {verdict(step['median'] <= 1e-6)}"))
    for name, label in [("rk4_step_on_ground", "`Vehicle::step` 1 ms, on the ground"),
                        ("imu_period_250hz_flying", "one 250 Hz IMU period in the server's substeps (1 × 4 ms RK4)")]:
        if name in bench:
            w(divan_row(label, bench[name]))
    if rotorpy:
        s = rotorpy["step_us"]
        w(f"| RotorPy {rotorpy['rotorpy']} `Multirotor.step()` 1 ms (solve_ivp RK45), same airframe | "
          f"{s['median']:.0f} µs | {s['min']:.0f}–{s['max']:.0f} µs, n={s['n']} | |")
    if step and rotorpy:
        ratio = rotorpy["step_us"]["median"] * 1e-6 / step["median"]
        w(f"| **ratio** | **{ratio:,.0f}×** faster | | ≥ 1000×: {verdict(ratio >= 1000)} |")
    w(f"\nLoad: {loads.get('divan: physics and codec', '?')} (divan), "
      f"{loads.get('RotorPy Multirotor.step', '?')} (RotorPy).")
    w("")

    # 2. codec
    heading("2. Codec: HIL_SENSOR encode + decode per second vs pymavlink")
    table_head("what", "median", "spread", "target")
    rt = bench.get("hil_sensor_round_trip")
    pym = by.get("pymavlink_codec", [None])[0]
    for name, label in [("hil_sensor_encode", "encode (samples → message → frame)"),
                        ("hil_sensor_decode", "decode (bytes → frame → message → samples)"),
                        ("hil_sensor_round_trip", "encode + decode")]:
        if name in bench:
            w(divan_row(f"hil-bench {label}", bench[name], per_s=True))
    if pym:
        s = pym["round_trips_per_s"]
        w(f"| pymavlink {pym['pymavlink']} `hil_sensor_encode().pack()` + `parse_char()` | "
          f"{s['median']:,.0f} /s | {s['min']:,.0f}–{s['max']:,.0f} /s, n={s['n']} | |")
    if rt and pym:
        ratio = (1 / rt["median"]) / pym["round_trips_per_s"]["median"]
        w(f"| **ratio** | **{ratio:.1f}×** | | ≥ 30×: {verdict(ratio >= 30)} |")
    w(f"\nBoth frames are {pym['frame_bytes'] if pym else '?'} bytes (MAVLink 2, trailing zeros truncated). "
      f"Load: {loads.get('pymavlink HIL_SENSOR encode+decode', '?')}.")
    w("")

    # 3. lockstep
    heading("3. Lockstep loop vs the raw ping-pong floor (`--speed max`, 250 Hz IMU)")
    w("Core placement (`taskset -c`): *same* = simulator end and firmware end both on core 0; *cross* = "
      "simulator end on core 0, firmware end on core 1. The floor's two ends are placed the same way. The "
      "ground station (the measuring end) is not pinned.")
    w("")
    table_head("socket", "placement", "floor round trips/s (RTT p50)", "echo cycles/s (% of floor)",
               "reference cycles/s (% of floor)", "RTF at 250 Hz, reference", "load")
    floors = {(r["socket"], r["placement"]): r for r in by.get("floor", [])}
    loops = {(r["run"]["socket"], r["run"]["firmware"], r["run"]["placement"]): r
             for r in by.get("lockstep", [])}
    targets = []
    for placement in ["same", "cross"]:
        for socket in ["udp", "tcp"]:
            f = floors.get((socket, placement))
            e = loops.get((socket, "echo", placement))
            r = loops.get((socket, "reference", placement))
            if not f:
                continue
            floor_rate = f["round_trips_per_s"]["median"]
            cells = [socket.upper(), placement,
                     f"{spread(f['round_trips_per_s'])} ({f['rtt_p50_us']['median']:.1f} µs)"]
            for loop, target in [(e, 0.5), (r, 0.4)]:
                if loop:
                    share = loop["cycles_per_s"]["median"] / floor_rate
                    targets.append(share >= target)
                    cells.append(f"{spread(loop['cycles_per_s'])} (**{100 * share:.0f} %**)")
                else:
                    cells.append("—")
            cells.append(spread(r["rtf"], 1) + "×" if r else "—")
            cells.append(loads.get(f"lockstep {socket} reference {placement}", "?"))
            w("| " + " | ".join(cells) + " |")
    w("")
    w("Targets: echo ≥ 50 % of the floor, reference firmware ≥ 40 %: "
      f"{verdict(all(targets)) if targets else '—'} "
      f"({sum(targets)} of {len(targets)} cells).")
    cpu_rows = []
    for key, r in sorted(loops.items()):
        cpu_rows.append(f"| {key[0].upper()} | {key[1]} | {key[2]} | {spread(r['server_cpu_percent'])} | "
                        f"{spread(r['firmware_cpu_percent'])} |")
    if cpu_rows:
        w("")
        w("CPU of each end during the measured window (% of one core):")
        w("")
        table_head("socket", "firmware", "placement", "server CPU %", "firmware CPU %")
        out.extend(cpu_rows)
    w("")

    # 4. in-process
    heading("4. In-process link (`Link::pair()`, server + reference firmware + ground station in one process)")
    ip = by.get("inprocess", [None])[0]
    if ip:
        table_head("what", "median (spread over seeds)", "target")
        w(f"| RTF of a flight (arm, take off, hover; {ip['sim_seconds']:.0f} s simulated, whole run) | "
          f"{spread(ip['rtf'])}× | ≥ 1000×: {verdict(ip['rtf']['median'] >= 1000)} |")
        w(f"| RTF while hovering | {spread(ip['hover_rtf'])}× | |")
        sw = ip["sweep"]
        w(f"| seed sweep, {sw['parallel']} flights at a time ({sw['flights']} flights) | "
          f"{sw['sim_s_per_wall_s']:,.0f} simulated s per wall s | |")
        w(f"\nRuntime: tokio {ip['runtime']}-thread; {ip['imu_hz']} Hz IMU; faults {ip['faults']}; "
          f"final altitude {spread(ip['altitude_m'], 2)} m. Load: {loads.get('in-process flights', '?')}.")
    w("")

    # 5. real time
    heading("5. Real time (`--mode realtime`, UDP loopback, cross-core)")
    table_head("IMU", "window", "arrival-interval jitter p50 / p99 / max (µs)", "missed periods",
               "server send lateness p50 / p99 / max (µs)", "server sends > ½ period late", "clock slips",
               "server CPU %", "load")
    rt_ok = []
    for r in by.get("realtime", []):
        j = r["probe"]["interval_jitter"]
        s = r.get("server_lateness_us") or {}
        hz = r["imu_hz"]
        rt_ok.append(j["p99_us"] <= 100 and (hz != 250 or r["probe"]["missed_periods"] == 0))
        if hz == 250:
            rt_ok.append(r["server_cpu_percent"] <= 5)
        w(f"| {hz} Hz | {r['seconds']:.0f} s | {j['p50_us']:.0f} / {j['p99_us']:.0f} / {j['max_us']:.0f} | "
          f"{r['probe']['missed_periods']} | {fmt(s.get('p50_us'))} / {fmt(s.get('p99_us'))} / "
          f"{fmt(s.get('max_us'))} | {fmt(s.get('over_half_period'))} | {r.get('clock_slips')} | {r['server_cpu_percent']:.1f} | "
          f"{loads.get(f'real time {hz} Hz', '?')} |")
    w("")
    w("Arrival intervals are measured at the firmware end (the echo firmware as a probe: |interval − period|, a "
      "gap over 1.5 periods is a missed period); lateness is the server's own count of how late each paced "
      "send left (its summary), and a send over half a period late is a missed period the server caused. Targets: p99 ≤ 100 µs, no missed period at 250 Hz, server CPU ≤ 5 % of a core "
      f"at 250 Hz: {verdict(all(rt_ok)) if rt_ok else '—'}.")
    w("")

    # 6. budget
    heading("6. Serial budget against a 921600-baud line (8N1: 92160 B/s per direction)")
    b = by.get("budget", [None])[0]
    if b:
        table_head("IMU", "bench → firmware B/s (% of line)", "firmware → bench B/s (% of line)",
                   "fits the 80 % limit")
        for s in b["sets"]:
            w(f"| {s['imu_hz']} Hz | {s['outbound_bytes_per_s']:,.0f} ({s['outbound_percent']:.1f} %) | "
              f"{s['inbound_bytes_per_s']:,.0f} ({s['inbound_percent']:.1f} %) | "
              f"{'yes' if s['fits'] else 'no'} |")
        w("")
        m = b["measured"]
        w(f"Per message at 250 Hz: the budget module's worst case (full payload) next to what a "
          f"{m['sim_seconds']:.0f} s in-process flight actually put on the firmware link (truncated MAVLink 2 "
          f"frames, per simulated second):")
        w("")
        table_head("direction", "message", "rate Hz", "worst-case frame B", "budget B/s", "measured B/s")
        s250 = next(s for s in b["sets"] if s["imu_hz"] == 250)
        for direction, items, measured in [("bench → firmware", s250["outbound"], m["to_firmware_bytes_per_s"]),
                                           ("firmware → bench", s250["inbound"], m["from_firmware_bytes_per_s"])]:
            seen = set()
            for i in items:
                name = i["message"].split()[0]  # "HEARTBEAT (until answered)" → HEARTBEAT
                seen.add(name)
                w(f"| {direction} | {i['message']} | {i['rate_hz']:g} | {i['frame_bytes']} | "
                  f"{i['bytes_per_s']:,.0f} | {fmt((measured or {}).get(name))} |")
            for name, value in sorted((measured or {}).items()):
                if name not in seen:
                    w(f"| {direction} | {name} (not budgeted) | | | | {fmt(value)} |")
    w("")

    # 7. recording
    heading("7. Recording: loop throughput with and without MCAP (alternating runs)")
    rec = by.get("recording", [None])[0]
    if rec:
        table_head("loop", "without, cycles/s", "with MCAP, cycles/s", "cost", "target")
        for key, label in [("udp_reference", f"UDP, reference firmware, {rec['placement']}-core"),
                           ("inprocess", "in-process flight")]:
            c = rec[key]
            w(f"| {label} | {spread(c['without_cycles_per_s'])} | {spread(c['with_cycles_per_s'])} | "
              f"{c['cost_percent']:.1f} % | ≤ 10 %: {verdict(c['cost_percent'] <= 10)} |")
        w(f"\nIn-process recording size: {spread(rec['inprocess_record_bytes'], 0, 1 / 1024 / 1024)} MiB for "
          f"{rec['inprocess_sim_seconds']:.0f} s simulated. Load: {loads.get('recording cost', '?')}.")
        comp = rec.get("inprocess_compression")
        if comp:
            chunks = comp["chunks"]
            own, *fast = chunks["levels"]
            others = ", ".join(f"level {f['level']} {spread(f['bytes_per_s'], 0, 1e-6)} MB/s ({f['ratio']:.1f}:1)"
                               for f in fast)
            w(f"\nThe compression alone (`benchmarks::compression`): the first in-process recording's "
              f"{chunks['chunks']} chunks, {chunks['uncompressed_bytes'] / 2**20:.1f} MiB of records "
              f"({comp['uncompressed_bytes_per_cycle']:,.0f} bytes per cycle), compressed again in one zstd call "
              f"per chunk at the recorder's level {own['level']}: {spread(own['bytes_per_s'], 0, 1e-6)} MB/s "
              f"({own['ratio']:.1f}:1), so no recorder of these bytes on one core keeps pace with more than "
              f"{comp['ceiling_cycles_per_s']:,.0f} cycles/s, against "
              f"{rec['inprocess']['without_cycles_per_s']['median']:,.0f} unrecorded; {others}.")
    w("")

    # 8. memory
    heading("8. Memory: peak RSS (VmHWM) during a bench-like flight")
    mem = by.get("memory", [None])[0]
    if mem:
        table_head("process", "peak RSS")
        w(f"| hil-server (recording) | {mem['server_peak_rss_mib']:.1f} MiB |")
        w(f"| hil-firmware | {mem['firmware_peak_rss_mib']:.1f} MiB |")
        w(f"\nFlight: UDP loopback, `--speed max`, `--record`, armed, taken off and hovering until "
          f"{mem['sim_seconds']:.0f} s simulated; recording {fmt((mem.get('record_bytes') or 0) / 2**20, 1)} MiB.")
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run", type=Path)
    parser.add_argument("--update", type=Path)
    args = parser.parse_args()
    text = build(args.run)
    (args.run / "results.md").write_text(text)
    print(text)
    if args.update:
        doc = args.update.read_text()
        if BEGIN not in doc or END not in doc:
            sys.exit(f"{args.update}: no {BEGIN} … {END} block to replace")
        head, rest = doc.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        args.update.write_text(f"{head}{BEGIN}\n{text}{END}{tail}")
        print(f"report.py: updated {args.update}", file=sys.stderr)


if __name__ == "__main__":
    main()
