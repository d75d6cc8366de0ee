"""The output contract: file names and column names, written once.

Coordinates everywhere are pixels with x = column, y = row and the origin at the
centre of the top-left pixel (so y points down the image). Fabric tensors P are
in px^2. Forces are in newtons when a pixel scale and f_sigma are known, else in
G^2 units. Every stage and every test uses these constants instead of strings.
"""

from __future__ import annotations

# --- per-frame files, in OUT/<frame-stem>/ -----------------------------------
DISKS_FILE = "disks.csv"
CONTACTS_FILE = "contacts.csv"
FABRIC_FILE = "fabric.csv"
CURVES_FILE = "curves.csv"
CHAINS_FILE = "chains.csv"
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
I = "i"              # int, disk id
J = "j"              # int, disk id (> i) or wall id (< 0)
KIND = "kind"        # KIND_DISK or KIND_WALL
KIND_DISK = "disk"
KIND_WALL = "wall"
GAP = "gap"          # px, surface separation (negative = overlap)
VALID = "valid"      # bool, confirmed by the photoelastic signal
CONTRAST = "contrast"  # validation statistic (docs/contacts.md), valid when > contacts.threshold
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

# --- curves.csv (predicted characteristics) --------------------------------------
LOAD = "load"        # int, load index (config order)
BRANCH = "branch"    # "+" or "-"
STEP = "step"        # int, 0 at the load point
DISK = "disk"        # int, grain visited (-1 when outside any grain)
BRANCH_PLUS = "+"
BRANCH_MINUS = "-"

FLAG = "flag"        # why a step is special: "elliptic", "boundary", ...

CURVE_COLUMNS = (LOAD, BRANCH, STEP, X, Y, DISK)

# per-load results of the tracer (curves.attrs["loads"], frame.json "loads")
A_PLUS = "A+"        # load component along t+ (compressive when > 0)
A_MINUS = "A-"       # load component along t-
TENSION = "tension"  # bool: the load lies outside the characteristic wedge

# --- chains.csv (observed chains) ----------------------------------------------
CHAIN = "chain"      # int, chain index
ORDER = "order"      # int, 0 at the load disk

CHAIN_COLUMNS = (CHAIN, ORDER, DISK, X, Y)

# --- loads (config and truth/loads.csv) -------------------------------------------
# LOAD, X, Y, FX, FY, DISK: a point load at (x, y) px on grain DISK.
INWARD_X = "inx"     # inward unit normal of the packing boundary at the load point
INWARD_Y = "iny"

# --- frame.json status ---------------------------------------------------------
STATUS_OK = "ok"
STATUS_FAILED = "failed"
STATUS_SKIPPED = "skipped"
STATUS_NOT_RUN = "not run"   # summary.csv / run.json: the run was interrupted before it
