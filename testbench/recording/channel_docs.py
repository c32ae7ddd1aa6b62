"""The channel tables of docs/channels.md, generated from :data:`testbench.recording.channels.CHANNELS`
(the contract; tests/test_mcap.py checks docs/channels.md and docs/recordings.md against them)."""

from __future__ import annotations

from testbench.recording.channels import CHANNELS, PROCESSED_NEVER, ChannelSpec, Leaf, registry


def fields_text(spec: ChannelSpec) -> str:
    """```header{stamp,frame_id}`, `angular_velocity{x,y,z}` (rad/s), ...``: the top-level fields."""
    parts = []
    by_top: dict[str, list[Leaf]] = {}
    for leaf in spec.leaves():
        by_top.setdefault(leaf.path.split(".")[0], []).append(leaf)
    for f in registry().fields(spec.schema_name):
        kids = by_top[f.name if f.array is None else f"{f.name}[]"]
        units = sorted({k.unit for k in kids if k.unit})
        unit = f" ({', '.join(units)})" if units else ""
        if f.array is not None:
            parts.append(f"`{f.name}[]`{unit}")
        elif "/" in f.type:
            names = [r.name for r in registry().fields(f.type)]
            parts.append(f"`{f.name}{{{','.join(names)}}}`{unit}")
        else:
            parts.append(f"`{f.name}`{unit}")
    return ", ".join(parts)


def simulated_tables() -> tuple[str, str]:
    """The two channel tables of docs/channels.md (every file; what runs add), from :data:`CHANNELS`."""
    head = "| topic | message type | carries | fields (units) |\n|---|---|---|---|\n"

    def row(spec: ChannelSpec, what: str) -> str:
        return f"| `{spec.topic}` | `{spec.schema_name}` | {what} | {fields_text(spec)} |\n"

    every = head + "".join(row(c, c.what) for c in CHANNELS if not c.run_only and c.simulated)
    runs = head + "".join(
        row(c, c.what if c.run_only else c.run_what)
        for c in CHANNELS
        if (c.run_only or c.run_what) and c.simulated
    )
    return every, runs


def processed_table() -> str:
    """The table (docs/recordings.md) of the channels of a processed recording (``testbench process``)."""
    head = "| topic | message type | in the file | carries |\n|---|---|---|---|\n"
    return head + "".join(
        f"| `{c.topic}` | `{c.schema_name}` | {c.processed} | {c.processed_what or c.what} |\n"
        for c in CHANNELS
        if c.processed != PROCESSED_NEVER
    )
