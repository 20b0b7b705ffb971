"""The long moves' section of results/README.md (one row per long-range scenario run)."""

from __future__ import annotations

from typing import Any


def _f(v: Any, fmt: str = ".4g") -> str:
    return "–" if v is None else format(float(v), fmt)


def is_longrange_summary(summary: dict[str, Any]) -> bool:
    """A summary.json written by the two-scale planner's run."""
    return "longrange" in summary.get("methods", {})


def smallest_eps_held(summary: dict[str, Any]) -> float | None:
    """The smallest tube (μm) a run was followed in: the ε study's followed rows and the main
    run's own ε when it was followed (None when neither)."""
    lr = summary.get("methods", {}).get("longrange", {})
    held = [float(r["eps_um"]) for r in summary.get("eps_study", []) if r.get("status") == "followed"]
    if lr.get("status") == "followed" and lr.get("eps_um") is not None:
        held.append(float(lr["eps_um"]))
    return min(held) if held else None


def longrange_section(summaries: list[tuple[str, dict[str, Any]]]) -> str:
    """Markdown: the long moves' table (empty string when there are none)."""
    rows = [(name, s) for name, s in summaries if is_longrange_summary(s)]
    if not rows:
        return ""
    out = [
        "\n## Long moves (two-scale planner)\n",
        "`python -m scenarios solve NAME` on the scenarios of `scenarios/data/longrange/` (see the README's section on "
        "long moves). *verdict*: `followed` only when one CVODES re-simulation of the final lab-frame field over the whole "
        "horizon, from the rest shape at the path's start, keeps the tracked point within ε of the path (as a curve) at "
        "every field switch and ends within ε of the path's end. *max dist* and *end dist* are that re-simulation's; "
        "*wiggle* is the largest sideways excursion of the tracked point about its chord within one cycle; *ε held* the "
        "smallest tube of the ε study that was followed; *heading growth* how many times a heading error at the start "
        "has grown by the end (open loop); *re-plans* the correction's windows that were re-planned (the swimmer more "
        "than a quarter of the plan's tube off the plan in force), of all windows; times are wall-clock on a shared machine. `longrange.csv` holds the applied "
        "field (Hx, Hy: lab frame, piecewise constant; H_par, H_perp: its body-frame value at the row's time; the file's "
        "first line says so: `# field held per row: Hx,Hy (lab frame)`) and the re-simulated trajectory.\n",
        "| scenario | verdict | Hmax (mT) | ε (μm) | mode | T (s) | cycles | E (mT² s) | max\\|H\\| (mT) | max dist (μm) | "
        "end dist (μm) | wiggle (μm) | ε held (μm) | heading growth | re-plans | planning (s) | correction + re-sim (s) | explicit |",
        "|" + "---|" * 18,
    ]
    for name, s in rows:
        lr = s["methods"]["longrange"]
        ex = s["methods"].get("explicit", {})
        st = s.get("scenario", {}).get("longrange", {})
        verdict = lr.get("status", "–")
        drift = lr.get("drift") or {}
        replans = f"{drift['replans']}/{drift['windows']}" if "replans" in drift and "windows" in drift else "–"
        if verdict != "followed":
            verdict = f"**{verdict}**"
        out.append(
            f"| [{name}]({name}/) | {verdict} | {_f(lr.get('hmax_mT'), 'g')} | {_f(lr.get('eps_um'), 'g')} | {st.get('mode', '–')} | "
            f"{_f(lr.get('T_s'))} | {lr.get('cycles', '–')} | {_f(lr.get('energy_mT2_s'))} | {_f(lr.get('max_field_mT'))} | "
            f"{_f(lr.get('max_distance_um'), '.3g')} | {_f(lr.get('end_distance_um'), '.3g')} | {_f(lr.get('wiggle_um'), '.3g')} | "
            f"{_f(smallest_eps_held(s), 'g')} | {_f(lr.get('heading_growth_measured'), '.3g')} | {replans} | "
            f"{_f(lr.get('planning_wall_s'), '.3g')} | {_f(lr.get('correction_wall_s'), '.3g')} | "
            f"{ex.get('status', '–')} at {_f(ex.get('t_end_s'), '.3g')} s |"
        )
    return "\n".join(out) + "\n"


__all__ = ["is_longrange_summary", "longrange_section", "smallest_eps_held"]
