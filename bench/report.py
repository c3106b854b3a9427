"""The benchmark suite's markdown table and plot, from its results.json rows."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _find(results: dict[str, Any], group: str, **match: Any) -> dict[str, Any]:
    for row in results["rows"]:
        spec = row["spec"]
        if row["group"] == group and all(spec.get(k) == v for k, v in match.items()):
            return row  # type: ignore[no-any-return]
    return {}


def _rate(row: dict[str, Any]) -> float | None:
    return row.get("rate") if row and "error" not in row else None


def _fmt(x: float | None, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}g}"


def _ratio(a: float | None, b: float | None) -> str:
    return "—" if a is None or not b else f"{a / b:.2f}"


def markdown(results: dict[str, Any]) -> str:
    m = results["machine"]
    lines = [f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_mb']} MB, Linux "
             f"{m['kernel']}, Python {m['python']}, numpy {m['numpy']}, zenoh {m['zenoh']}; "
             f"{results['when']}; `{results['command']}`.", ""]
    measured = {r["group"] for r in results["rows"]}  # (suite.py --only: some groups)
    sections = [("uf", _uf), ("peers", _peers), ("messages", _messages), ("learn", _learn),
                ("scale", _scale), ("big", _big), ("sensing", _sensing), ("memory", _memory)]
    lines += _targets(results)
    for group, section in sections:
        lines += section(results) if group in measured else []
    lines += _equality(results)
    return "\n".join(lines) + "\n"


def _equality(results: dict[str, Any]) -> list[str]:
    checked = [r for r in results["rows"] if "equal_to_inprocess" in r]
    if not checked:
        return []
    equal = [r for r in checked if r["equal_to_inprocess"]]
    sizes = sorted({r["spec"].get("n", 20) for r in checked})
    differ = [f"{r['spec'].get('task', 'uf')} N={r['spec'].get('n', 20)} "
              f"{r['spec'].get('wire', 'per-agent')}" for r in checked if r not in equal]
    return [f"**Equality**: {len(equal)} of {len(checked)} distributed runs (N = "
            f"{', '.join(map(str, sizes))}; both wire modes) gave the in-process trajectory "
            "bit for bit" + (f"; differ: {', '.join(differ)}" if differ else "") + ".", ""]


def _targets(results: dict[str, Any]) -> list[str]:
    """Issue 16's targets, each a figure of this run against its reference in this run."""
    sizes = sorted({r["spec"]["n"] for r in results["rows"] if r["group"] == "scale"})
    big = sorted({r["spec"]["n"] for r in results["rows"] if r["group"] == "big"})
    rows: list[tuple[str, float | None, float | None, float]] = []
    if sizes:
        n = sizes[-1]
        f = {"group": "scale", "n": n, "wire": "per-host"}
        form = _rate(_find(results, kind="run", mode="distributed", task="formation",
                           recorder=True, **f))
        bare = _rate(_find(results, kind="bare", task="formation", **f))
        rows.append((f"{n} agents, {results['hosts']} hosts, per-host wire: vs its bare loop",
                     form, bare, 0.25))
        for every in (None, 10):
            ren = _rate(_find(results, kind="run", mode="distributed", task="rendezvous",
                              fiedler_every=every, **f))
            rows.append((f"{n} rendezvous unicycles, per-host wire: vs the {n}-agent formation"
                         + (" (lambda_2 every 10th tick)" if every else ""), ren, form, 0.8))
    for n in big:
        for every, want in ((1, 20.0), (10, 40.0)):
            rate = _rate(_find(results, "big", kind="run", mode="inprocess", n=n,
                               fiedler_every=every))
            rows.append((f"{n} agents in process, lambda_2 every "
                         + ("tick" if every == 1 else f"{every}th tick") + ": ticks/s",
                         rate, None, want))
    uf = _rate(_find(results, "uf", kind="run", mode="distributed", recorder=None))
    uf_bare = _rate(_find(results, "uf", kind="bare", recorder=None))
    rows.append(("uf_formation, 20 agent processes: vs its bare loop", uf, uf_bare, 0.6))
    fastest = _fastest_peer(results)
    if fastest:  # issue 25
        rows.append((f"uf_formation, 20 agent processes: vs the fastest peer's bare loop "
                     f"({_peer_name(fastest)})", uf, _rate(fastest), 2.0))
    lines = ["**Targets** (issues 16 and 25; each figure against its reference in this same "
             "run):", "",
             "| figure | value | target | met |", "|---|---|---|---|"]
    for label, value, reference, target in rows:
        figure = value if reference is None else (value / reference if value and reference
                                                  else None)
        met = "—" if figure is None else ("yes" if figure >= target else "no")
        shown = _fmt(figure) if reference is None else _ratio(value, reference)
        wanted = f"≥ {target:g}" + ("" if reference is None else "×")
        lines.append(f"| {label} | {shown} | {wanted} | {met} |")
    return [*lines, ""]


def _uf(results: dict[str, Any]) -> list[str]:
    bare_rec = _rate(_find(results, "uf", kind="bare", recorder=True))
    bare = _rate(_find(results, "uf", kind="bare", recorder=None))
    rec = _find(results, "uf", kind="run", mode="distributed", recorder=True)
    norec = _find(results, "uf", kind="run", mode="distributed", recorder=None)
    inproc = _rate(_find(results, "uf", kind="run", mode="inprocess"))
    return [
        "**uf_formation** (20 agent processes, per-agent wire):", "",
        "| loop | ticks/s | vs bare loop |", "|---|---|---|",
        f"| bare Zenoh loop, state sink | {_fmt(bare_rec)} | 1.00 |",
        f"| distributed, recorder on | {_fmt(_rate(rec))} | {_ratio(_rate(rec), bare_rec)} |",
        f"| bare Zenoh loop, no sink | {_fmt(bare)} | 1.00 |",
        f"| distributed, no recorder | {_fmt(_rate(norec))} | {_ratio(_rate(norec), bare)} |",
        f"| in-process | {_fmt(inproc)} | {_ratio(inproc, bare)} |", "",
        f"Start-up until the first tick: {_fmt(rec.get('startup_s'), 2)} s with the recorder; "
        f"recorder overhead {_overhead(_rate(norec), _rate(rec))}.", "",
    ]


def _peer_name(row: dict[str, Any]) -> str:
    spec = row["spec"]
    return "HELICS, " + spec.get("core", "ipc") + " core" if spec["peer"] == "helics" else "Mosaik"


def _fastest_peer(results: dict[str, Any]) -> dict[str, Any]:
    rows = [r for r in results["rows"] if r["group"] == "peers" and _rate(r)]
    return max(rows, key=lambda r: float(r["rate"]), default={})


def _peers(results: dict[str, Any]) -> list[str]:
    """Issue 25: the bare loops of two co-simulation peers against Tether's, this run."""
    rows = [r for r in results["rows"] if r["group"] == "peers"]
    if not rows:
        return []
    uf = _rate(_find(results, "uf", kind="run", mode="distributed", recorder=None))
    bare = _rate(_find(results, "uf", kind="bare", recorder=None))
    lines = ["**Co-simulation peers** (issue 25: the bare lock-step loops of HELICS "
             f"{_version_of(results, 'helics')} and Mosaik {_version_of(results, 'mosaik')} "
             "with uf_formation's processes: a world and one process per agent, one round "
             f"trip per step, {rows[0].get('ticks', '—')} steps, Tether's per-agent message "
             f"sizes ({rows[0].get('sensor_bytes', '—')} B out, "
             f"{rows[0].get('command_bytes', '—')} B back); nothing computed; each measured "
             "between two of the uf rows above, in this run):", "",
             "| loop | steps/s | uf_formation distributed / it | Tether's bare loop / it |",
             "|---|---|---|---|",
             f"| Tether, distributed uf_formation, no recorder | {_fmt(uf)} | 1.00 | "
             f"{_ratio(bare, uf)} |",
             f"| Tether, bare Zenoh loop, no sink | {_fmt(bare)} | {_ratio(uf, bare)} | 1.00 |"]
    lines += [f"| {_peer_name(r)}, bare loop | {_fmt(_rate(r))} | {_ratio(uf, _rate(r))} | "
              f"{_ratio(bare, _rate(r))} |" for r in rows]
    return [*lines, ""]


def _version_of(results: dict[str, Any], package: str) -> str:
    return str(results["machine"].get(package, "?"))


def _messages(results: dict[str, Any]) -> list[str]:
    """Issue 21: each run with a 64-byte message from every agent every tick, against the
    same run without messages, in this same suite run."""
    talk_uf = _rate(_find(results, "messages", mode="distributed", n=None))
    quiet_uf = _rate(_find(results, "uf", kind="run", mode="distributed", recorder=None))
    lines = ["**Neighbour messages** (issue 21: every agent sends 64 bytes to its neighbours "
             "every tick; the same run without messages in this run):", "",
             "| run | with messages (ticks/s) | without | ratio | target |",
             "|---|---|---|---|---|",
             f"| uf_formation, 20 agent processes, no recorder | {_fmt(talk_uf)} "
             f"| {_fmt(quiet_uf)} | {_ratio(talk_uf, quiet_uf)} | ≥ 0.85 |"]
    big = [r for r in results["rows"] if r["group"] == "messages" and r["spec"].get("n")]
    for row in big:
        spec = row["spec"]
        quiet = _rate(_find(results, "scale", kind="run", mode="distributed", task="formation",
                            n=spec["n"], wire="per-host", recorder=True))
        lines.append(f"| grid formation, {spec['n']} agents over {results['hosts']} hosts, "
                     f"per-host wire, recorder on | {_fmt(_rate(row))} | {_fmt(quiet)} "
                     f"| {_ratio(_rate(row), quiet)} | ≥ 0.7 |")
    return [*lines, ""]


def _learn(results: dict[str, Any]) -> list[str]:
    """Issue 23: the PettingZoo environment's steps against the in-process run of the same
    scenario in this same suite run (target 0.8)."""
    rows = [r for r in results["rows"] if r["group"] == "learn"]
    if not rows:
        return []
    lines = ["**PettingZoo environment** (issue 23: `tether.envs.parallel_env` stepped with "
             "the in-process run's own controls (the same trajectory; with an MLP policy "
             "evaluated on the observations too), or with random actions (every agent moves "
             "every tick), against `tether run --inprocess` of the same scenario in this "
             "run):", "",
             "| scenario | actions | env steps/s | agent-steps/s | in-process ticks/s | ratio "
             "| target |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        spec = row["spec"]
        if "n" in spec and spec.get("file") is None and spec["n"] > 20:
            name = f"grid formation, {spec['n']} agents"
            ref = _rate(_find(results, "scale", kind="run", mode="inprocess", task="formation",
                              n=spec["n"]))
        else:
            name = "uf_formation, 20 agents"
            ref = _rate(_find(results, "uf", kind="run", mode="inprocess"))
        actions = ("random" if spec.get("actions") == "random" else
                   "the run's controls" + (" + MLP policy" if spec.get("policy") else ""))
        lines.append(f"| {name} | {actions} | {_fmt(_rate(row))} | "
                     f"{_fmt(row.get('agent_steps_per_s'))} | {_fmt(ref)} | "
                     f"{_ratio(_rate(row), ref)} | ≥ 0.8 |")
    return [*lines, ""]


def _overhead(without: float | None, with_: float | None) -> str:
    return "—" if not without or with_ is None else f"{100 * (1 - with_ / without):.0f}%"


def _scale(results: dict[str, Any]) -> list[str]:
    sizes = sorted({r["spec"]["n"] for r in results["rows"] if r["group"] == "scale"})
    lines = [f"**Scale** (grid formation, {results['hosts']} agent hosts, recorder on; "
             "ratios against the bare loop with the same processes and messages):", "",
             "| N | per-agent wire | vs bare | per-host wire | vs bare | per-host / per-agent "
             "| in-process | rendezvous per-host | rendezvous in-process |",
             "|---|---|---|---|---|---|---|---|---|"]
    for n in sizes:
        f = {"group": "scale", "n": n, "task": "formation"}
        pa = _rate(_find(results, kind="run", mode="distributed", wire="per-agent", **f))
        pa_bare = _rate(_find(results, kind="bare", wire="per-agent", **f))
        ph = _rate(_find(results, kind="run", mode="distributed", wire="per-host",
                         recorder=True, **f))
        ph_bare = _rate(_find(results, kind="bare", wire="per-host", **f))
        inproc = _rate(_find(results, kind="run", mode="inprocess", **f))
        r = {"group": "scale", "n": n, "task": "rendezvous"}
        rph = _rate(_find(results, kind="run", mode="distributed", fiedler_every=None, **r))
        rin = _rate(_find(results, kind="run", mode="inprocess", **r))
        lines.append(f"| {n} | {_fmt(pa)} | {_ratio(pa, pa_bare)} | {_fmt(ph)} | "
                     f"{_ratio(ph, ph_bare)} | {_ratio(ph, pa)} | {_fmt(inproc)} | {_fmt(rph)} | "
                     f"{_fmt(rin)} |")
    if sizes:
        n = sizes[-1]
        f = {"group": "scale", "n": n, "task": "formation", "wire": "per-host"}
        on = _rate(_find(results, kind="run", mode="distributed", recorder=True, **f))
        off = _rate(_find(results, kind="run", mode="distributed", recorder=None, **f))
        lines += ["", f"Recorder overhead at N = {n}, per-host wire: {_overhead(off, on)} "
                      f"({_fmt(off)} ticks/s without, {_fmt(on)} with)."]
    return [*lines, ""]


def _big(results: dict[str, Any]) -> list[str]:
    sizes = sorted({r["spec"]["n"] for r in results["rows"] if r["group"] == "big"})
    if not sizes:
        return []
    lines = ["**Largest runs** (grid formation, no recorder):", "",
             "| N | in-process, lambda_2 every tick | in-process, every 10th | "
             f"distributed per-host ({results['hosts']} hosts), every 10th | vs bare | "
             "world peak RSS |", "|---|---|---|---|---|---|"]
    for n in sizes:
        f = {"group": "big", "n": n}
        every1 = _rate(_find(results, kind="run", mode="inprocess", fiedler_every=1, **f))
        every10 = _rate(_find(results, kind="run", mode="inprocess", fiedler_every=10, **f))
        dist = _find(results, kind="run", mode="distributed", **f)
        bare = _rate(_find(results, kind="bare", **f))
        world = dist.get("peak_mb", {}).get("world")
        lines.append(f"| {n} | {_fmt(every1)} | {_fmt(every10)} | {_fmt(_rate(dist))} | "
                     f"{_ratio(_rate(dist), bare)} | {_fmt(world, 4)} MB |")
    return [*lines, ""]


def _sensing(results: dict[str, Any]) -> list[str]:
    rows = sorted((r for r in results["rows"] if r["group"] == "sensing" and "error" not in r),
                  key=lambda r: r["spec"]["n"])
    lines = ["**World sensing per tick** (neighbour pairs + every reading; from nothing best "
             "of 5, and as the world does it, kept lists, mean over the states of a run):", "",
             "| N | kept lists (ms) | k-d tree (ms) | all pairs (ms) |", "|---|---|---|---|"]
    lines += [f"| {r['spec']['n']} | {_fmt(r.get('lists_ms'))} | {r['tree_ms']:.3g} | "
              f"{_fmt(r.get('all_pairs_ms'))} |" for r in rows]
    return [*lines, ""]


def _memory(results: dict[str, Any]) -> list[str]:
    uf = _find(results, "uf", kind="run", mode="distributed", recorder=True)
    sizes = sorted({r["spec"]["n"] for r in results["rows"] if r["group"] == "scale"})
    host = _find(results, "scale", kind="run", mode="distributed", wire="per-host",
                 task="formation", recorder=True, n=sizes[-1]) if sizes else {}
    per = host.get("spec", {}).get("per_process", 0)
    long_run = _find(results, "memory")
    lines = [
        "**Memory** (peak resident set size):", "",
        f"- one agent process (uf_formation): {_fmt(uf.get('agent_process_peak_mb'))} MB",
        f"- an agent host of {per} agents (N = {sizes[-1] if sizes else '—'}, per-host wire): "
        f"{_fmt(host.get('agent_process_peak_mb'))} MB",
    ]
    if long_run.get("recorder_mb_q4") is not None:  # a quick run does not measure it
        lines.append(f"- the recorder over a {long_run.get('ticks', '—')}-tick run: "
                     f"{_fmt(long_run.get('recorder_mb_q2'))} MB (second quarter) → "
                     f"{_fmt(long_run.get('recorder_mb_q4'))} MB (last quarter)")
    return [*lines, ""]


def plot(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    series = [("distributed, per-agent wire", {"mode": "distributed", "wire": "per-agent"}),
              ("distributed, per-host wire", {"mode": "distributed", "wire": "per-host",
                                              "recorder": True}),
              ("in-process", {"mode": "inprocess"})]
    for label, match in series:
        points = sorted((r["spec"]["n"], r["rate"]) for r in results["rows"]
                        if r["group"] in ("scale", "big") and r["spec"].get("kind") == "run"
                        and r["spec"].get("task") == "formation" and "rate" in r
                        and r["spec"].get("fiedler_every", 1) == 1
                        and all(r["spec"].get(k) == v for k, v in match.items()))
        if points:
            ax.plot(*zip(*points, strict=True), marker="o", label=label)
    ax.axhline(10.0, color="grey", lw=0.8, ls="--", label="real time at dt = 0.1 s")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("agents N")
    ax.set_ylabel("ticks per second")
    ax.set_title(f"Grid formation, {results['hosts']} agent hosts, recorder on (distributed)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
