"""Per-frame stage graph: which stages a request and a frame need, and running them.

``plan`` turns the requested outputs into the set of stages to run (each stage pulls
in what it depends on); ``process_frame`` runs that plan on one frame, writes the
frame's outputs atomically through a sink, and returns the frame's summary row. A
stage that fails marks the frame failed with a one-line error naming the stage;
what was already written stays. Stages that a frame cannot use (no load point, no
fringe signal...) are skipped with the reason recorded in ``frame.json``.

The science lives in the stage modules; this module only wires them.
"""

from __future__ import annotations

# stage -> stages it needs (order of this dict is the execution order)
STAGES: dict[str, tuple[str, ...]] = {
    "detect": (),
    "walls": ("detect",),
    "contacts": ("detect", "walls"),
    "photo": ("detect", "contacts"),
    "fabric": ("detect", "contacts", "walls"),
    "loads": ("detect", "contacts", "walls"),
    "trace": ("fabric", "loads"),
    "chains": ("photo", "loads"),
    "forces": ("detect", "contacts", "photo", "fabric", "loads"),
    "score": ("trace", "chains"),
    "overlay": (),
}


# dependencies a stage runs without when they were skipped (it is planned after them and
# uses what they give when they ran): chains without a load are the strong network's chains,
# forces without one are the contacts' alone (and without a fabric, no closure residual)
SOFT_DEPS: dict[str, tuple[str, ...]] = {"chains": ("loads",), "forces": ("loads", "fabric")}


# requested output -> the stage that produces it
OUTPUT_STAGE = {
    "disks": "detect",
    "contacts": "contacts",
    "fabric": "fabric",
    "curves": "trace",
    "chains": "chains",
    "forces": "forces",
    "score": "score",
    "overlay": "overlay",
}


ALL_OUTPUTS = tuple(OUTPUT_STAGE)


def expand_outputs(outputs: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Requested outputs with 'all' expanded, in canonical order."""
    req = set(outputs)
    if "all" in req:
        return ALL_OUTPUTS
    return tuple(o for o in ALL_OUTPUTS if o in req)


def plan(outputs: list[str] | tuple[str, ...]) -> list[str]:
    """Stages needed for the requested outputs, in execution order.

    >>> plan(["disks", "contacts"])
    ['detect', 'walls', 'contacts']
    """
    need: set[str] = set()

    def add(stage: str) -> None:
        if stage in need:
            return
        need.add(stage)
        for dep in STAGES[stage]:
            add(dep)

    for out in expand_outputs(outputs):
        add(OUTPUT_STAGE[out])
    return [s for s in STAGES if s in need]
