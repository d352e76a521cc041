"""The weak-subspace stage's part of the report: the variants against plain Gauss-Newton, set by set."""

from __future__ import annotations

import numpy as np

from ..table import Column, Table, is_quantity_unit, number, quantity


def objective_table(o, unit) -> Table:
    """Each data set's objectives: Gauss-Newton, the selected variant, the change, the best variant."""
    cell = (lambda v: quantity(v, unit)) if is_quantity_unit(unit) else number
    cols = [Column("solution", align="left")] + [
        Column(lbl, unit="" if is_quantity_unit(unit) else unit) for lbl in o.objective_labels]
    t = Table(cols, css="subspace", title="Objectives of the solutions on each data set:",
              notes=("change: selected - Gauss-Newton (negative: the variant is better on that norm); "
                     "-: the objective needs line labels that this data set lacks.",))
    for which, F in o.F.items():
        t.group(f"{which} data")
        gn = o.F_gauss_newton[which]
        t.add("Gauss-Newton", *(cell(v) for v in gn))
        if o.selected >= 0:
            sel = F[o.selected]
            t.add("selected", *(cell(v) for v in sel))
            t.add("change", *(cell(v) for v in sel - gn))
        if len(F) > 1:
            best = [np.nan if np.isnan(col).all() else np.nanmin(col) for col in F.T]
            t.add("best of the variants", *(cell(v) for v in best))
    return t


def report_items(o, unit) -> list:
    """Variants against the plain Gauss-Newton solution, set by set, with the choice (lines and a table)."""
    chosen = "the plain Gauss-Newton solution (no variant beats it)" if o.selected < 0 else \
        f"variant {o.selected} of {len(o.X)}"
    items = [f"Subspace stage: {o.message}; {len(o.labels)} free variables ({', '.join(o.labels)}); "
             f"selection rule {o.rule!r}",
             f"  selected: {chosen}", objective_table(o, unit)]
    if "validation" in o.F and o.selected >= 0:
        dv = o.F["validation"][o.selected] - o.F_gauss_newton["validation"]
        verdict = ("better than" if np.nanmax(dv) < 0 else "worse than" if np.nanmin(dv) > 0
                   else "mixed (better on some norms, worse on others) against")
        items.append(f"On the validation data the selected variant is {verdict} plain Gauss-Newton. "
                     f"Tuning fits the calibration set; only errors the model lacks can be compensated, "
                     f"noise cannot.")
    return items
