"""The plots and ``summary.md`` of a sweep: what people would rather look at than read.

- ``cost_vs_<key>.png`` for every swept input: the closed loop's fuel-equivalent cost and
  the DP's total cost of every job against the value (the mean per value as a line);
- ``pareto_fuel_battery.png``: closed-loop fuel against the battery energy drawn, coloured
  by Gamma_e, one line through the Gamma_e values of each combination of the other inputs,
  the non-dominated jobs of each line (less fuel only for more battery energy) ringed;
- ``heatmap_<a>__<b>.png``: the mean closed-loop cost over the other inputs for two swept
  inputs (the spec's ``heatmap`` or the first two swept).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hev_dp_planner.studies.sweep_job import STATUS_OK  # noqa: E402
from hev_dp_planner.studies.sweep_spec import SweepSpec  # noqa: E402

__all__ = ['write_report', 'pareto_front']

LOOP_COST = 'loop_equivalent_cost_g'
DP_COST = 'total_cost_g'


def _slug(text: str) -> str:
    return re.sub(r'[^A-Za-z0-9]+', '_', text).strip('_')


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _positions(values: Sequence[Any]) -> tuple[list[float], list[Any] | None]:
    """x positions of values: themselves when numeric, else category indices (and labels)."""
    if _numeric(values):
        return [float(v) for v in values], None
    cats = list(dict.fromkeys(str(v) for v in values))
    return [float(cats.index(str(v))) for v in values], cats


def pareto_front(fuel: Sequence[float], energy: Sequence[float]) -> list[int]:
    """Indices of the non-dominated points (no other has both less fuel and less battery
    energy), sorted by battery energy."""
    idx = sorted(range(len(fuel)), key=lambda i: (energy[i], fuel[i]))
    front, best = [], math.inf
    for i in idx:
        if fuel[i] < best:
            front.append(i)
            best = fuel[i]
    return front


def _cost_plot(rows: list[dict[str, Any]], key: str, swept: Sequence[str],
               folder: Path) -> Path:
    """Cost against one swept key; a line (mean per value) for each value of the first
    other swept key with at most 8 values (e.g. one per route), else one line."""
    vals = [r.get(key) for r in rows]
    x, cats = _positions(vals)
    by = next((k for k in swept if k != key
               and len({str(r.get(k)) for r in rows}) <= 8), None)
    groups = list(dict.fromkeys(str(r.get(by)) for r in rows)) if by else ['']
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    for n, g in enumerate(groups):
        idx = [i for i, r in enumerate(rows) if not by or str(r.get(by)) == g]
        colour = colours[n % len(colours)]
        for col, style, marker, what in ((LOOP_COST, '-', 'o', 'closed loop'),
                                         (DP_COST, '--', 'x', 'DP plan')):
            y = {i: float(rows[i].get(col, np.nan)) for i in idx}
            ax.scatter([x[i] for i in idx], [y[i] for i in idx], s=20, alpha=0.5,
                       color=colour, marker=marker)
            xs = sorted({x[i] for i in idx})
            means = [np.nanmean([y[i] for i in idx if x[i] == v]) for v in xs]
            label = f'{what}' + (f', {by} {g}' if by else '')
            ax.plot(xs, means, style, color=colour, lw=1.4, label=label)
    if cats is not None:
        ax.set_xticks(range(len(cats)))
        ax.set_xticklabels(cats, rotation=20, ha='right', fontsize=8)
    ax.set_xlabel(key)
    ax.set_ylabel('cost (g of fuel)')
    ax.set_title(f'Cost against {key}: closed-loop fuel-equivalent (solid, o) and DP total '
                 '(dashed, x)\nlines: mean per value', fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, folder / f'cost_vs_{_slug(key)}.png')


def _pareto_plot(rows: list[dict[str, Any]], swept: Sequence[str], folder: Path) -> Path:
    fuel = [float(r['loop_fuel_g']) for r in rows]
    energy = [float(r['loop_battery_energy_kj']) for r in rows]
    gamma = [float(r.get('gamma_e', np.nan)) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.6))
    others = [k for k in swept if k != 'gamma_e']
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(rows):
        groups.setdefault(tuple(str(r.get(k)) for k in others), []).append(i)
    sc = ax.scatter(energy, fuel, c=gamma, cmap='viridis', s=28, zorder=3)
    ringed = False
    for n, (g, idx) in enumerate(groups.items()):
        # the front over Gamma_e of one combination of the other inputs (route, ...)
        front = [idx[i] for i in pareto_front([fuel[i] for i in idx], [energy[i] for i in idx])]
        if len(idx) > 1:
            idx = sorted(idx, key=lambda i: gamma[i])
            label = ', '.join(f'{k} {v}' for k, v in zip(others, g)) if n < 8 else None
            ax.plot([energy[i] for i in idx], [fuel[i] for i in idx], lw=0.8, alpha=0.6,
                    label=label)
        ax.scatter([energy[i] for i in front], [fuel[i] for i in front], s=90,
                   facecolors='none', edgecolors='tab:red', zorder=4,
                   label=None if ringed else 'non-dominated (per line)')
        ringed = True
    fig.colorbar(sc, ax=ax, label='Gamma_e (g/kJ)')
    ax.set_xlabel('battery energy drawn (kJ, < 0: charged)')
    ax.set_ylabel('closed-loop fuel (g)')
    ax.set_title('Fuel against battery energy over Gamma_e')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, folder / 'pareto_fuel_battery.png')


def _heatmap(rows: list[dict[str, Any]], a: str, b: str, folder: Path) -> Path:
    xa = list(dict.fromkeys(r.get(a) for r in rows))
    yb = list(dict.fromkeys(r.get(b) for r in rows))
    if _numeric(xa):
        xa = sorted(xa)
    if _numeric(yb):
        yb = sorted(yb)
    grid = np.full((len(yb), len(xa)), np.nan)
    for j, vb in enumerate(yb):
        for i, va in enumerate(xa):
            c = [float(r[LOOP_COST]) for r in rows if r.get(a) == va and r.get(b) == vb]
            if c:
                grid[j, i] = float(np.mean(c))
    fig, ax = plt.subplots(figsize=(1.2 * len(xa) + 3, 0.7 * len(yb) + 2.5))
    im = ax.imshow(grid, cmap='viridis_r', aspect='auto', origin='lower')
    for j in range(len(yb)):
        for i in range(len(xa)):
            if np.isfinite(grid[j, i]):
                light = im.norm(grid[j, i]) < 0.5      # viridis_r: low values are light
                ax.text(i, j, f'{grid[j, i]:.1f}', ha='center', va='center', fontsize=8,
                        color='k' if light else 'w')
    ax.set_xticks(range(len(xa)))
    ax.set_xticklabels([str(v) for v in xa], fontsize=8, rotation=20)
    ax.set_yticks(range(len(yb)))
    ax.set_yticklabels([str(v) for v in yb], fontsize=8)
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    fig.colorbar(im, ax=ax, label='closed-loop fuel-equivalent cost (g), mean')
    ax.set_title(f'Cost over {a} and {b}')
    return _save(fig, folder / f'heatmap_{_slug(a)}__{_slug(b)}.png')


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v)


def write_report(rows: list[dict[str, Any]], spec: SweepSpec, out: Path,
                 wall_s: float = float('nan')) -> Path:
    """Write the plots of the ok rows and ``summary.md`` linking them; returns its path."""
    out = Path(out)
    ok = [r for r in rows if r.get('status') == STATUS_OK]
    failed = [r for r in rows if r.get('status') != STATUS_OK]
    plots: list[Path] = []
    if ok:
        for key in spec.swept:
            plots.append(_cost_plot(ok, key, spec.swept, out))
        if len(ok) >= 2:
            plots.append(_pareto_plot(ok, spec.swept, out))
        if spec.heatmap is not None:
            plots.append(_heatmap(ok, spec.heatmap[0], spec.heatmap[1], out))
    lines = [f'# Sweep: {spec.name}', '',
             f'{len(spec.jobs)} jobs ({", ".join(spec.swept) or "nothing"} swept): '
             f'{len(ok)} ok, {len(failed)} failed. '
             + (f'Last run: {wall_s:.1f} s of wall time.' if math.isfinite(wall_s) else ''),
             '', '- table: [results.parquet](results.parquet), [results.csv](results.csv) '
             '(one row per job; `rows.jsonl` is the journal `--resume` reads)']
    lines += [f'- ![{p.stem}]({p.name}) [{p.name}]({p.name})' for p in plots]
    if ok:
        best = sorted(ok, key=lambda r: float(r[LOOP_COST]))[:5]
        cols = list(spec.swept) or ['route']
        lines += ['', '## Lowest closed-loop cost', '',
                  '| ' + ' | '.join(cols + ['loop cost g', 'loop fuel g', 'final SoC',
                                            'DP cost g', 'engine starts']) + ' |',
                  '|' + '---|' * (len(cols) + 5)]
        for r in best:
            lines.append('| ' + ' | '.join([_fmt(r.get(c)) for c in cols] + [
                _fmt(r[LOOP_COST]), _fmt(r['loop_fuel_g']), _fmt(r['loop_soc_final']),
                _fmt(r.get(DP_COST)), _fmt(r.get('loop_engine_starts'))]) + ' |')
    if failed:
        lines += ['', '## Failed jobs', '']
        for r in failed[:20]:
            where = ', '.join(f'{c} {_fmt(r.get(c))}' for c in (spec.swept or ('route',)))
            lines.append(f'- `{r["job"]}` ({where}): {r.get("status")}: {r.get("error")}')
        if len(failed) > 20:
            lines.append(f'- ... and {len(failed) - 20} more (column `error` of the table)')
    path = out / 'summary.md'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path
