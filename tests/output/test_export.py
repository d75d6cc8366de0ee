"""PeGS conventions: 1-based centres, PeGS edge codes, the centers file's layout."""

from __future__ import annotations

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.output.export import export_pegs, pegs_tables
from photoelastic.pipeline.cli import main


def test_pegs_tables_number_from_one_and_code_the_walls():
    disks = pd.DataFrame({schema.ID: [5, 7, 9], schema.X: [0.0, 10.0, 20.0],
                          schema.Y: [3.0, 3.0, 3.0], schema.R: [4.0, 4.0, 4.0]})
    contacts = pd.DataFrame({
        schema.I: [5, 7, 5, 9, 9, 7], schema.J: [7, 9, -1, -2, -4, 9],
        schema.X: [5.0, 15.0, -4.0, 24.0, 20.0, 15.0], schema.Y: [3.0] * 6,
        schema.GAP: [0.0, 0.1, 0.2, 0.5, 0.1, 0.0],
        schema.VALID: [True, True, True, True, True, False]})
    forces = pd.DataFrame({schema.I: [5], schema.J: [7], schema.FN: [3.0], schema.FT: [4.0]})
    centers, pairs = pegs_tables(disks, contacts, forces)
    # MATLAB's (1, 1) is the centre of the top-left pixel, our (0, 0)
    np.testing.assert_array_equal(centers[["x", "y"]].to_numpy(), [[1, 4], [11, 4], [21, 4]])
    # left wall -1; disk 9 touches the right wall (gap 0.5) and the bottom one (0.1): the
    # nearer wins (PeGS has one edge per particle): bottom = 2
    assert centers["edge"].tolist() == [-1, 0, 2]
    # valid contacts only; disks as 1-based rows, a wall as j = 0 and its edge code
    assert pairs[["i", "j", "edge"]].to_numpy().tolist() == [
        [1, 2, 0], [2, 3, 0], [1, 0, -1], [3, 0, 1], [3, 0, 2]]
    assert pairs["x"].tolist()[:2] == [6.0, 16.0]
    # beta: the contact's angle from i's centre (0 toward +x, image axes); alpha and f from
    # the fitted forces where there are any (tan alpha = ft / fn, |f|)
    np.testing.assert_allclose(pairs["beta"].tolist()[:3], [0.0, 0.0, np.pi])
    np.testing.assert_allclose([pairs["alpha"][0], pairs["f"][0]], [np.arctan2(4, 3), 5.0])
    assert pairs["f"][1:].isna().all()


def test_export_writes_a_pegs_centers_file_per_frame(real_run, tmp_path, capsys):
    dest = tmp_path / "pegs"
    assert main(["export", str(real_run), "--to", str(dest)]) == 0
    files = sorted(dest.glob("*_centers.txt"))
    assert len(files) == 3 and "3 frame(s)" in capsys.readouterr().out
    got = pd.read_csv(files[0], header=None, names=["x", "y", "r", "edge"])
    frame = files[0].name[:-len("_centers.txt")]
    disks = pd.read_csv(real_run / frame / schema.DISKS_FILE)
    np.testing.assert_allclose(got["x"], disks[schema.X] + 1.0, atol=1e-6)
    assert set(got["edge"]) <= {-2, -1, 0, 1, 2}
    # round trip of the layout: the contacts file read back is our valid contacts
    pairs = pd.read_csv(dest / f"{frame}_contacts.txt")
    assert list(pairs.columns) == ["i", "j", "edge", "x", "y", "beta", "alpha", "f", "gap"]
    cont = pd.read_csv(real_run / frame / schema.CONTACTS_FILE)
    valid = cont[cont[schema.VALID]]
    assert len(pairs) == len(valid)
    rows = dict(zip(disks[schema.ID], range(1, len(disks) + 1)))
    disk_rows = valid[valid[schema.J] >= 0]
    got = pairs[pairs["j"] > 0]
    assert (pairs[pairs["j"] == 0]["edge"] != 0).all()
    assert sorted(zip(got["i"], got["j"])) == sorted(
        (rows[i], rows[j]) for i, j in zip(disk_rows[schema.I], disk_rows[schema.J]))
    walls = pd.read_csv(dest / f"{frame}_walls.txt")
    assert list(walls.columns) == ["edge", "x0", "y0", "nx", "ny"]
    assert export_pegs(real_run, dest) and main(["export", "--pegs", str(tmp_path / "no")]) == 2
