"""The report of the benchmarks: one block of text per benchmark, the summary line of each, and
the JSON document of every figure."""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rsmps.bench.machine import software_info

NOTE = (
    "Measurements of this machine at this moment, not properties of the code alone: other load "
    "on the machine, CPU frequency and memory change them. Compare only figures taken together."
)
SCHEMA_VERSION = 1


def _bytes(b: float) -> str:
    for unit, scale in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if abs(b) >= scale:
            return f"{b / scale:.2f} {unit}"
    return f"{b:.0f} B"


def _seconds(s: float) -> str:
    if s >= 1.0:
        return f"{s:.3f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.3f} ms"
    return f"{s * 1e6:.1f} us"


def _display_path(path: str) -> str:
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def format_block(r: dict[str, Any], machine: dict[str, Any]) -> str:
    """The human-readable block of one benchmark."""
    p = r["particles"]
    c = r["case"]
    ls = r["last_step"]
    m = r["memory"]
    s = r["setup_seconds"]
    load = machine.get("load_average")
    load_text = f", load average {load[0]:.2f} (1 min) at start" if load else ""
    mem_total = machine.get("memory_bytes")
    mem_text = f", {_bytes(mem_total)} RAM" if mem_total else ""
    override = ", ".join(f"{k} = {v}" for k, v in c["overrides"].items())
    lines = [
        f"== {r['benchmark']}: {r['description']}",
        f"   ({NOTE})",
        f"  machine      {machine['cpu_model']}, {machine['logical_cpus']} logical CPUs "
        f"({machine['usable_cpus']} usable){mem_text}{load_text}; "
        f"{machine['vector_loops']} vector loops",
        f"  threads      {r['threads']}",
        f"  case         {_display_path(c['file'])}"
        + (f" with {override}" if override else "")
        + f" (l0 = {c['spacing_m'] * 1e3:g} mm, dt = {c['time_step_s']:g} s, "
        f"{c['preconditioner']} PCG to {c['pcg_tolerance']:g})",
        "  start        "
        + (
            f"checkpoint of {_display_path(r['start']['checkpoint'])} at t = "
            f"{r['start']['time_s']:g} s"
            if r["start"]["checkpoint"]
            else "the tank at rest (t = 0)"
        ),
        f"  particles    {p['total']:,} (fluid {p['fluid']:,}, wall {p['wall']:,}, "
        f"dummy {p['dummy']:,})",
        f"  steps        {r['steps']:,} measured, after {r['warmup_steps']} warm-up step"
        f"{'' if r['warmup_steps'] == 1 else 's'} "
        f"({r['simulated_time_s']:g} s simulated)",
        f"  wall         {r['wall_seconds']:.3f} s "
        f"({r['wall_seconds_per_simulated_second']:.4g} wall s per simulated s)",
        f"  per step     {_seconds(r['seconds_per_step'])}",
        f"  throughput   {r['particle_steps_per_second']:.4g} particle-steps/s",
        f"  PCG          {r['pcg_iterations_per_step']:.2f} iterations per step (mean)",
        f"  last step    {ls['unknowns']:,} unknowns, {ls['matrix_entries']:,} matrix entries "
        f"({ls['matrix_entries'] / max(ls['unknowns'], 1):.1f} per row), "
        f"{ls['neighbor_pairs']:,} neighbour-list entries",
        "  phases       per step       % of step",
    ]
    for name, ph in r["phases"].items():
        lines.append(f"    {name:<12} {_seconds(ph['seconds_per_step']):>11}  {ph['percent']:7.1f}")
    above = m["peak_above_start_bytes_per_particle"]
    above_text = (
        f"; {above:,.0f} B per particle above the {_bytes(m['rss_before_setup_bytes'])} "
        "resident before set-up"
        if above is not None
        else ""
    )
    bw = r.get("bandwidth")
    if bw:
        lines.append(
            f"  bandwidth    PCG matrix product {bw['matvec_gb_per_s']:.1f} GB/s "
            f"({bw['matvec_bytes'] / 1e6:.1f} MB in {_seconds(bw['matvec_seconds'])}); "
            f"STREAM triad {bw['triad_same_size_gb_per_s']:.1f} GB/s over the same bytes "
            f"({100 * bw['matvec_fraction_of_triad_same_size']:.0f} %), "
            f"{bw['triad_large_gb_per_s']:.1f} GB/s over 768 MiB "
            f"({100 * bw['matvec_fraction_of_triad_large']:.0f} %)"
        )
    sc = r.get("scaling")
    if sc:
        t = sc["threads"]
        by_phase = ", ".join(
            f"{k} {v:.2f}x" for k, v in sc["phase_speedup"].items() if k != "probes"
        )
        lines.append(
            f"  scaling      1 -> {t} threads {sc['speedup']:.2f}x "
            f"({_seconds(sc['seconds_per_step']['1'])} / "
            f"{_seconds(sc['seconds_per_step'][str(t)])} per step, {sc['steps_each']} steps "
            f"each, alternately); by phase: {by_phase}; the machine in the same minutes: "
            f"compute-bound reference {sc['machine_speedup']['compute']:.2f}x, "
            f"triad over 768 MiB {sc['machine_speedup']['triad']:.2f}x"
        )
    lines += [
        f"  peak memory  {_bytes(m['peak_rss_bytes'])} (process peak RSS), "
        f"{m['peak_rss_bytes_per_particle']:,.0f} B per particle{above_text}",
        f"  set-up       {_seconds(s['total'])}: build particles {_seconds(s['build_particles'])}, "
        f"create Simulation {_seconds(s['create_simulation'])}, "
        f"load case {_seconds(s['load_case'])}",
    ]
    return "\n".join(lines)


def format_summary(results: list[dict[str, Any]]) -> str:
    """One line per benchmark: particles, time per step, throughput, PCG, memory, scaling."""
    lines = ["summary (this machine, this moment):"]
    for r in results:
        lines.append(
            f"  {r['benchmark']}  {r['particles']['total']:>9,} particles  "
            f"{_seconds(r['seconds_per_step']):>11}/step  "
            f"{r['particle_steps_per_second']:.3g} particle-steps/s  "
            f"PCG {r['pcg_iterations_per_step']:.1f} it/step  "
            f"{r['memory']['peak_rss_bytes_per_particle']:,.0f} B/particle"
            + (
                f"  1 -> {r['scaling']['threads']} threads {r['scaling']['speedup']:.2f}x"
                if r.get("scaling")
                else ""
            )
        )
    return "\n".join(lines)


def write_document(path: Path, results: list[dict[str, Any]], machine: dict[str, Any]) -> None:
    """The JSON document of `results` (every figure, the machine and the software) at `path`,
    written whole or not at all."""
    doc = {
        "schema_version": SCHEMA_VERSION,
        "note": NOTE,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine,
        "software": software_info(),
        "benchmarks": results,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
