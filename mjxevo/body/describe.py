"""A JSON-ready description of a body and its CPG network (used by `mjxevo body`)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from mjxevo.body.descriptors import Grid, descriptors
from mjxevo.body.tree import Body
from mjxevo.brain.genotype import GENES_PER_ROW, brain_layout


def describe_body(body: Body, grid: Grid = "to_grid") -> dict[str, Any]:
    """Modules, DoF order, CPG connections and descriptors (on `grid`, see `body.descriptors`)."""
    layout = brain_layout(body)
    dofs = body.dof_modules
    modules = [
        {
            "index": m.index,
            "id": m.id,
            "type": m.type.name.lower(),
            "parent": m.parent if m.parent >= 0 else None,
            "slot": body.slot_name(m.index),
            "rotation": m.rotation,
            "rotation_rad": m.rotation * math.pi / 2,
            "chain_length": m.chain_length,
            "decoder_position": list(m.decoder_position),
            "grid_position": list(body.grid_position(m.index)),
        }
        for m in body.modules
    ]
    n = layout.network.num_cpgs
    connections = [
        {
            "cpgs": [lo, hi],
            "modules": [dofs[lo], dofs[hi]],
            "gene": int(gene),
            "row": int(gene) // GENES_PER_ROW,
            "slot": int(gene) % GENES_PER_ROW,
        }
        for (lo, hi), gene in zip(layout.network.connections, layout.gene_indices[n:])
    ]
    return {
        "num_modules": body.num_modules,
        "modules": modules,
        "dof_order": [
            {"cpg": k, "module": i, "module_id": body.modules[i].id, "row": layout.rows[k], "gene": int(layout.gene_indices[k])}
            for k, i in enumerate(dofs)
        ],
        "cpg_connections": connections,
        "num_cpg_params": layout.num_params,
        "descriptor_grid": grid,
        "descriptors": dataclasses.asdict(descriptors(body, grid)),
    }
