"""The store's rows as typed records, with each instance's shape, layout and delta_theta."""

from __future__ import annotations

import re
from pathlib import Path

from blabench.instance import load_instance
from blabench.records import CellRecord, record_of
from blabench.report.model import _natural
from blabench.store import instance_file

_NAME_SHAPE = re.compile(r"([A-Za-z]+)-m\d+")
_GENERATED = re.compile(r"[A-Za-z]+-m\d+-s\d+(\[.*\])?")  # a generator's name: hook-m23-s1


def _instance_facts(folder: Path, keys) -> dict[str, tuple[str, str, float | None]]:
    """Each instance key's (shape, layout, delta_theta), from the kept instance file.

    The shape and layout come from the instance's ``meta`` (the generator's record),
    else from its name (``hook-m23-s1``, a ``-side`` suffix or ``layout=side`` in the
    brackets of a generated name; ``around``, the generator's default, for another
    generator's name, ``unknown`` for any other); delta_theta from its params, None
    when the file cannot be read.
    """
    facts = {}
    for key in keys:
        name = key.rpartition("@")[0] or key
        shape = layout = None
        delta = None
        try:
            inst = load_instance(instance_file(folder, key))
        except Exception:  # noqa: BLE001 - a lost file loses its delta_theta, no more
            inst = None
        if inst is not None:
            delta = float(inst.params.delta_theta)
            meta = inst.meta if isinstance(inst.meta, dict) else {}
            if isinstance(meta.get("shape"), str):
                shape = meta["shape"]
            opts = meta.get("options")
            if isinstance(opts, dict) and isinstance(opts.get("layout"), str):
                layout = opts["layout"]
        if shape is None:
            found = _NAME_SHAPE.match(name)
            shape = found.group(1) if found else "other"
        if layout is None:
            if name.endswith("-side") or re.search(r"\[[^]]*\blayout=side\b", name):
                layout = "side"
            else:  # the generator's default, for a generator's name; else not known
                layout = "around" if _GENERATED.fullmatch(name) else "unknown"
        facts[key] = (shape, layout, delta)
    return facts


def _shown_names(keys) -> dict[str, str]:
    """How a report names each instance key: its name, with the tag where two names clash."""
    names: dict[str, list[str]] = {}
    for key in keys:
        names.setdefault(key.rpartition("@")[0] or key, []).append(key)
    return {key: (name if len(same) == 1 else key) for name, same in names.items() for key in same}


def _records(folder: Path, df) -> list[CellRecord]:
    """The store's rows as typed records, instances in natural order (m23 before m100)."""
    rows = df.to_dict("records")
    keys = sorted({r["instance"] for r in rows}, key=_natural)
    shown = _shown_names(keys)
    facts = _instance_facts(folder, keys)
    records = [record_of(r, facts[r["instance"]], shown[r["instance"]]) for r in rows]
    return sorted(records, key=lambda r: (_natural(r.instance), r.kind, _natural(r.method)))
