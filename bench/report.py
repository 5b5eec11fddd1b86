"""Rows of the benchmark table: a figure, its anchor, the ratio, the target, met or not."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class Target:
    """A target on either the ratio or the absolute value of ours: ``what <op> bound``."""

    on: str        # 'ratio' (ours/anchor) or 'value' (ours, in the row's unit)
    op: str        # '<=' or '>='
    bound: float
    text: str = ''

    def met(self, row: Row) -> bool | None:
        value = row.ratio if self.on == 'ratio' else row.ours
        if value is None or not math.isfinite(value):
            return None
        return value <= self.bound if self.op == '<=' else value >= self.bound


@dataclass
class Row:
    section: str
    name: str
    unit: str                      # 's' (per call/period), '1/s' (rate), '' (plain number)
    ours: float | None = None
    anchor: float | None = None
    anchor_name: str = ''
    better: str = 'lower'          # of ours (and the ratio): 'lower' or 'higher'
    target: Target | None = None
    note: str = ''
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        if self.ours is None or self.anchor is None or self.anchor == 0:
            return None
        return self.ours / self.anchor

    @property
    def met(self) -> bool | None:
        return None if self.target is None else self.target.met(self)

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        d['ratio'] = self.ratio
        d['met'] = self.met
        d['target'] = None if self.target is None else {
            **asdict(self.target), 'text': self.target_text()}
        return d

    def target_text(self) -> str:
        if self.target is None:
            return ''
        if self.target.text:
            return self.target.text
        what = 'ratio' if self.target.on == 'ratio' else 'ours'
        return f'{what} {self.target.op} {format_value(self.target.bound, self.unit)}'


def format_value(value: float | None, unit: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '-'
    if unit == 's':
        if abs(value) < 1e-6:
            return f'{value * 1e9:.0f} ns'
        if abs(value) < 1e-3:
            return f'{value * 1e6:.2f} us'
        if abs(value) < 1.0:
            return f'{value * 1e3:.3f} ms'
        return f'{value:.2f} s'
    if unit == '1/s':
        if value >= 1e6:
            return f'{value:.3g}/s'
        return f'{value:,.0f}/s'
    if unit == 'x':
        return f'{value:.3g}x'
    return f'{value:.3g}{(" " + unit) if unit else ""}'


def format_table(rows: list[Row]) -> str:
    header = ['figure', 'ours', 'anchor', 'ours/anchor', 'target', 'met']
    lines: list[list[str]] = []
    section = None
    out: list[str] = []
    table: list[tuple[str | None, list[str]]] = []
    for r in rows:
        ratio = r.ratio
        ratio_text = '-' if ratio is None else f'{ratio:.3g} ({r.better} better)'
        met = {True: 'yes', False: 'NO', None: '-'}[r.met]
        anchor = format_value(r.anchor, r.unit)
        if r.anchor is not None and r.anchor_name:
            anchor = f'{anchor} [{r.anchor_name}]'
        cells = [r.name, format_value(r.ours, r.unit), anchor, ratio_text, r.target_text(), met]
        table.append((r.section, cells))
        lines.append(cells)
    widths = [max(len(h), *(len(c[i]) for c in lines)) if lines else len(h)
              for i, h in enumerate(header)]

    def fmt(cells: list[str]) -> str:
        return '| ' + ' | '.join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + ' |'

    out.append(fmt(header))
    out.append('|' + '|'.join('-' * (w + 2) for w in widths) + '|')
    for sec, cells in table:
        if sec != section:
            section = sec
            out.append(fmt([f'**{sec}**'] + [''] * (len(header) - 1)))
        out.append(fmt(cells))
    notes = [f'- {r.section} / {r.name}: {r.note}' for r in rows if r.note]
    if notes:
        out.append('')
        out.append('notes:')
        out.extend(notes)
    return '\n'.join(out)
