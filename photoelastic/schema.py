"""The output contract: file names, column names and dtypes per table, written once.

Coordinates everywhere are pixels with x = column, y = row and the origin at the
centre of the top-left pixel (so y points down the image). Fabric tensors P are
in px^2. Forces are in newtons when a pixel scale and f_sigma are known, else in
G^2 units. Every stage and every test uses these constants instead of strings.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, TypedDict

if TYPE_CHECKING:
    import pandas as pd

# --- per-frame files, in OUT/<frame-stem>/ -----------------------------------
DISKS_FILE = "disks.csv"
CONTACTS_FILE = "contacts.csv"
FABRIC_FILE = "fabric.csv"
CURVES_FILE = "curves.csv"
CHAINS_FILE = "chains.csv"
FORCES_FILE = "forces.csv"
BALANCE_FILE = "balance.csv"
RESIDUAL_FILE = "residual.png"
SCORE_FILE = "score.json"
OVERLAY_FILE = "overlay.png"
FRAME_FILE = "frame.json"

# --- per-run files, in OUT/ ---------------------------------------------------
SUMMARY_FILE = "summary.csv"
RUN_FILE = "run.json"
REPORT_FILE = "report.html"

# --- synthetic scene folders (ground truth in the same schema) ---------------
TRUTH_DIR = "truth"
SCENE_FILE = "scene.json"
LOADS_FILE = "loads.csv"

# --- disks.csv ----------------------------------------------------------------
ID = "id"            # int, row id within the frame (contacts refer to it)
X = "x"              # px, column
Y = "y"              # px, row
R = "r"              # px, radius
QUALITY = "quality"  # 0..1, fit quality of the disk edge (1 = perfect circle edge)
BORDER = "border"    # bool, disk cut by the image border (kept, flagged)
TRACK = "track"      # int, persistent id across the frames of a time series
G2 = "g2"            # mean G^2 over the disk interior (rim excluded), intensity^2/px^2
FORCE = "force"      # N (calibrated) or G^2 units
SATURATED = "saturated"  # bool, G^2 beyond the calibrated linear range

DISK_COLUMNS = (ID, X, Y, R, QUALITY, BORDER)

# --- contacts.csv ---------------------------------------------------------------
I = "i"  # noqa: E741  (the contacts table column i: its name says what it holds)  int, disk id
J = "j"              # int, disk id (> i) or wall id (< 0)
KIND = "kind"        # KIND_DISK or KIND_WALL
KIND_DISK = "disk"
KIND_WALL = "wall"
GAP = "gap"          # px, surface separation (negative = overlap)
VALID = "valid"      # bool, confirmed by the photoelastic signal
CONTRAST = "contrast"  # validation statistic (docs/contacts.md), valid when > contacts.threshold
GAP_DIP = "gap_dip"  # visible-gap statistic of a disk pair (docs/contacts.md), not valid > 0.5
FIT_EVIDENCE = "fit_evidence"  # force-fit evidence, with contacts.force_fit (docs/contacts.md)
FIT_FORCE = "fit_force"  # force fit's normal force of a tested candidate, fringe-px
FX = "fx"            # force on disk i exerted by j (or by the wall), x component
FY = "fy"            # ... y component (truth files; measured files when available)

CONTACT_COLUMNS = (I, J, X, Y, KIND)

# --- fabric.csv -----------------------------------------------------------------
PXX = "pxx"          # px^2
PXY = "pxy"          # px^2
PYY = "pyy"          # px^2
AREA = "area"        # px^2, quadron area A^g
REGIME = "regime"    # one of REGIMES
DET = "det"          # px^4, det P
NLOOPS = "nloops"    # int, loops around the grain

HYPERBOLIC = "hyperbolic"
ELLIPTIC = "elliptic"
DEGENERATE = "degenerate"
BOUNDARY = "boundary"
RATTLER = "rattler"
REGIMES = (HYPERBOLIC, ELLIPTIC, DEGENERATE, BOUNDARY, RATTLER)

FABRIC_COLUMNS = (ID, PXX, PXY, PYY, AREA, REGIME)
# with the forces output: each grain's Love-Weber stress from its fitted contact forces
# (force units / px, compression < 0; theory.closure) and its closure residual
SXX = "sxx"
SXY = "sxy"
SYY = "syy"
CLOSURE = "closure"            # |p_yy s_xx + p_xx s_yy - 2 p_xy s_xy| / (|P| |s|), 0..1
CLOSURE_NULL = "closure_null"  # the same with P from a random other grain

# --- curves.csv (predicted characteristics) --------------------------------------
LOAD = "load"        # int, load index (config order)
BRANCH = "branch"    # "+" or "-"
STEP = "step"        # int, 0 at the load point
DISK = "disk"        # int, grain visited (-1 when outside any grain)
BRANCH_PLUS = "+"
BRANCH_MINUS = "-"

FLAG = "flag"        # why a step is special: "elliptic", "boundary", ...

CURVE_COLUMNS = (LOAD, BRANCH, STEP, X, Y, DISK)

# per-load results of the tracer (FrameData.load_traces, frame.json "loads", score load_split)
A_PLUS = "A+"        # load component along t+ (compressive when > 0)
A_MINUS = "A-"       # load component along t-
TENSION = "tension"  # bool: the load lies outside the characteristic wedge

# --- chains.csv (observed chains) ----------------------------------------------
CHAIN = "chain"      # int, chain index
ORDER = "order"      # int, 0 at the load disk

CHAIN_COLUMNS = (CHAIN, ORDER, DISK, X, Y)

# --- forces.csv (contact forces fitted to the fringes) and balance.csv (per disk) ----
# I, J, X, Y, KIND as contacts.csv; FX, FY the force on disk i by j; newtons with
# photo.f_sigma and input.px_per_mm, else fringe-px (q = F px_per_m / f_sigma)
FN = "fn"            # normal force, >= 0 pressing
FT = "ft"            # tangential force along (-uy, ux), u from i's centre to the contact
FN_ERR = "fn_err"    # standard error of fn (the two disks' estimates combined)
FT_ERR = "ft_err"
FN_I = "fn_i"        # fn as disk i's fringes alone give it
FT_I = "ft_i"
FN_J = "fn_j"        # ... disk j's (NaN for a wall contact)
FT_J = "ft_j"
FX_NET = "fx_net"    # net force of a disk's fitted forces (and loads), x
FY_NET = "fy_net"
FORCE_IMBALANCE = "force_imbalance"    # |net force| / sum |f| (0: balanced)
TORQUE_IMBALANCE = "torque_imbalance"  # |sum r ft| / (r sum |f|)
FIT_RMS = "fit_rms"  # residual RMS of the disk's fit, units of its patch's spread
MISFIT = "misfit"  # the fit's residual variance over the disk's pixel-noise variance (~1: fit)
N_FORCES = "n_forces"  # forces fitted on the disk
SUSPECT = "suspect"  # bool: a disk of the contact is out of balance by > forces.BALANCE_TOL

# --- loads (config and truth/loads.csv) -------------------------------------------
# LOAD, X, Y, FX, FY, DISK: a point load at (x, y) px on grain DISK.
INWARD_X = "inx"     # inward unit normal of the packing boundary at the load point
INWARD_Y = "iny"
SOURCE = "source"    # int: the [[loads]] entry of a row (a line load: a row per pressed disk)

# --- frame.json status ---------------------------------------------------------
STATUS_OK = "ok"
STATUS_FAILED = "failed"
STATUS_SKIPPED = "skipped"
STATUS_NOT_RUN = "not run"   # summary.csv / run.json: the run was interrupted before it


# --- tables: columns and dtypes ----------------------------------------------------
#: dtype kinds: "int", "float", "bool", "text" (object or pandas string)
_KINDS = {"int": "int64", "float": "float64", "bool": "bool", "text": "object"}


@dataclasses.dataclass(frozen=True)
class Table:
    """One table of the contract.

    ``columns``: what its stage writes, in order, name -> dtype kind; ``required``: the
    columns every table of this name has (truth files included); ``optional``: columns
    some runs add (a stage option, a later stage).
    """

    name: str
    columns: dict[str, str]
    required: tuple[str, ...]
    optional: dict[str, str] = dataclasses.field(default_factory=dict)

    def kind(self, column: str) -> str | None:
        """The dtype kind of ``column``, None when the contract does not name it."""
        return self.columns.get(column, self.optional.get(column))


TABLES: dict[str, Table] = {t.name: t for t in (
    Table("disks", {ID: "int", X: "float", Y: "float", R: "float", QUALITY: "float",
                    BORDER: "bool"}, DISK_COLUMNS[:4],
          {TRACK: "int", G2: "float", FORCE: "float", SATURATED: "bool"}),
    Table("contacts", {I: "int", J: "int", X: "float", Y: "float", KIND: "text",
                       GAP: "float", VALID: "bool", G2: "float", CONTRAST: "float",
                       GAP_DIP: "float"},
          CONTACT_COLUMNS, {FORCE: "float", FX: "float", FY: "float", FIT_EVIDENCE: "float",
                            FIT_FORCE: "float"}),
    Table("fabric", {ID: "int", PXX: "float", PXY: "float", PYY: "float", AREA: "float",
                     REGIME: "text"}, FABRIC_COLUMNS, {DET: "float", NLOOPS: "int",
                                                       SXX: "float", SXY: "float",
                                                       SYY: "float", CLOSURE: "float",
                                                       CLOSURE_NULL: "float"}),
    Table("loads", {LOAD: "int", X: "float", Y: "float", FX: "float", FY: "float",
                    DISK: "int"}, (LOAD, X, Y), {INWARD_X: "float", INWARD_Y: "float",
                                                 SOURCE: "int"}),
    Table("curves", {LOAD: "int", BRANCH: "text", STEP: "int", X: "float", Y: "float",
                     DISK: "int"}, CURVE_COLUMNS, {REGIME: "text", FLAG: "text"}),
    Table("chains", {CHAIN: "int", ORDER: "int", DISK: "int", X: "float", Y: "float",
                     LOAD: "int", BRANCH: "text"}, CHAIN_COLUMNS),
    Table("forces", {I: "int", J: "int", X: "float", Y: "float", KIND: "text", FN: "float",
                     FT: "float", FN_ERR: "float", FT_ERR: "float", FX: "float", FY: "float",
                     FN_I: "float", FT_I: "float", FN_J: "float", FT_J: "float",
                     SATURATED: "bool", SUSPECT: "bool"}, (I, J, FN, FT)),
    Table("balance", {ID: "int", FX_NET: "float", FY_NET: "float", FORCE_IMBALANCE: "float",
                      TORQUE_IMBALANCE: "float", FIT_RMS: "float", MISFIT: "float",
                      N_FORCES: "int"},
          (ID, FORCE_IMBALANCE, TORQUE_IMBALANCE)),
)}


def _table(name: str) -> Table:
    try:
        return TABLES[name]
    except KeyError:
        raise ValueError(f"schema: no table {name!r} (one of {', '.join(TABLES)})") from None


def empty(name: str) -> pd.DataFrame:
    """An empty table ``name`` with the columns its stage writes, in order, and their dtypes."""
    import pandas as pd
    t = _table(name)
    return pd.DataFrame({c: pd.Series(dtype=_KINDS[k]) for c, k in t.columns.items()})


def _fits(kind: str, dtype: Any) -> bool:
    import pandas as pd
    if kind == "int":
        return pd.api.types.is_integer_dtype(dtype)
    if kind == "float":   # integer-valued floats read back from CSV come as integers
        return pd.api.types.is_float_dtype(dtype) or pd.api.types.is_integer_dtype(dtype)
    if kind == "bool":
        return pd.api.types.is_bool_dtype(dtype)
    return pd.api.types.is_object_dtype(dtype) or pd.api.types.is_string_dtype(dtype)


def check(name: str, df: pd.DataFrame) -> pd.DataFrame:
    """Check ``df`` against table ``name``: its required columns are present, and every
    column the contract names has a dtype of the right kind (an empty table may have
    text columns anywhere: CSV readers cannot tell). Returns ``df``; raises ValueError
    naming the table and the first wrong column."""
    t = _table(name)
    missing = [c for c in t.required if c not in df.columns]
    if missing:
        raise ValueError(f"{name}: missing column {missing[0]!r} (needs {', '.join(t.required)})")
    for c in df.columns:
        kind = t.kind(str(c))
        if kind is None or (not len(df) and _fits("text", df[c].dtype)):
            continue
        if not _fits(kind, df[c].dtype):
            raise ValueError(f"{name}: column {c!r} is {df[c].dtype}, expected {kind}")
    return df


# --- the tracer's per-load record and the frame's score --------------------------------
#: one load's trace: its split onto the two characteristics and why each branch stopped
LoadTrace = TypedDict("LoadTrace", {
    "load": int, "A+": "float | None", "A-": "float | None", "tension": "bool | None",
    "split": str, "start_disk": "int | None", "theta_deg": "float | None",
    "stop_plus": "str | None", "stop_minus": "str | None",
    "elliptic_plus": "list[int]", "elliptic_minus": "list[int]"}, total=False)


class Score(TypedDict, total=False):
    """A frame's score.json (photoelastic.score.score_frame; docs/scoring.md).

    Per-width metrics are dicts keyed by ``score.width_key(w)`` ("0.5", "1", ...).
    """

    scored: bool
    reason: str | None
    diameter: float | None
    widths: list[float]
    frac_hyperbolic: float | None
    n_traced_grains: int
    tension: bool | None
    load_split: list[LoadTrace]
    dropped_rays: list[list[Any]]
    empty_rays: list[list[Any]]
    f1: dict[str, float | None]
    precision: dict[str, float | None]
    recall: dict[str, float | None]
    coherence_depth_d: dict[str, float | None]
    frechet_d: float | None
    direction_error_deg: float | None
    jaccard: float | None
    n_rays: int
    n_chains: int
    n_pairs: int
    n_unmatched_rays: int
    n_unmatched_chains: int
    pairs: list[dict[str, Any]]
    unmatched_rays: list[Any]
    unmatched_chains: list[Any]
    empty_chains: list[Any]
    nulls: dict[str, dict[str, Any]]
    skill: dict[str, dict[str, float | None]]
    skill_vs_best_null: dict[str, float | None]
    departures: list[dict[str, Any]]
    closure: dict[str, Any]      # with the forces output: theory.closure.closure_summary
    notes: list[str]
