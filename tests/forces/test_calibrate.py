"""photoelastic.forces.fringe_constant: f_sigma from diametric disks of known load."""

from __future__ import annotations

import numpy as np
import pytest

from photoelastic.forces.calibrate import fringe_constant
from photoelastic.photo.calibration import render_diametric

F_SIGMA, PX_PER_MM, R = 100.0, 10.0, 25.0


def _frames(loads, *, noise, polarity="dark", seed=0):
    rng = np.random.default_rng(seed)
    r_m = R / (PX_PER_MM * 1000.0)
    imgs = [render_diametric(f / (r_m * F_SIGMA), radius_px=R, polarity=polarity)
            for f in loads]
    imgs = [im + noise * rng.standard_normal(im.shape).astype(np.float32) for im in imgs]
    c = (imgs[0].shape[0] - 1) / 2.0
    return imgs, np.tile([c, c, R], (len(loads), 1))


@pytest.mark.parametrize("polarity", ["dark", "bright"])
@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_fringe_constant_is_recovered_from_known_loads(noise, polarity):
    loads = [0.05, 0.1, 0.2, 0.3, 0.4]           # centre fringe orders 0.25-2.0
    imgs, disks = _frames(loads, noise=noise, polarity=polarity)
    cal = fringe_constant(imgs, loads, disks, px_per_mm=PX_PER_MM)
    # the renderer is the fit's own diametric (Flamant) field: within 2 % (measured < 1 %)
    assert cal.f_sigma == pytest.approx(F_SIGMA, rel=0.02)
    assert np.isfinite(cal.f_sigma_err) and cal.f_sigma_err < 0.05 * F_SIGMA
    assert len(cal.q) == len(loads) and max(abs(v) for v in cal.residual) < 0.05


def test_one_frame_gives_the_fit_error_and_bad_input_is_named():
    imgs, disks = _frames([0.2], noise=0.05)
    cal = fringe_constant(imgs, [0.2], disks, px_per_mm=PX_PER_MM)
    assert cal.f_sigma == pytest.approx(F_SIGMA, rel=0.03)
    assert 0 < cal.f_sigma_err < 0.1 * F_SIGMA
    with pytest.raises(ValueError, match="positive"):
        fringe_constant(imgs, [-1.0], disks, px_per_mm=PX_PER_MM)
    with pytest.raises(ValueError, match="one of each"):
        fringe_constant(imgs, [0.1, 0.2], disks, px_per_mm=PX_PER_MM)


def test_the_calibrate_command_reads_frames_and_prints_f_sigma(tmp_path, capsys):
    import cv2

    from photoelastic.pipeline.cli import main
    loads = [0.1, 0.2, 0.3]
    imgs, _ = _frames(loads, noise=0.02)
    pad = 40
    for k, im in enumerate(imgs):
        fr = np.pad(np.clip(im, 0, 1), pad)
        yy, xx = np.mgrid[:fr.shape[0], :fr.shape[1]]
        c = (fr.shape[0] - 1) / 2.0
        disk = (np.hypot(xx - c, yy - c) <= R).astype(np.float32) * 0.8 + 0.1
        rgb = np.dstack([np.zeros_like(fr), fr, disk])     # OpenCV order: B, G, R
        cv2.imwrite(str(tmp_path / f"cal_{k}.png"), np.round(rgb * 65535).astype(np.uint16))
    cfg = tmp_path / "cal.toml"
    cfg.write_text('[input]\nlayout = "channels"\nparticle_channel = "red"\n'
                   'fringe_channel = "green"\npx_per_mm = 10.0\n'
                   '[detect]\nradius_min = 20.0\nradius_max = 30.0\n')
    code = main(["calibrate", str(tmp_path), "--loads", "0.1,0.2,0.3", "--config", str(cfg)])
    out = capsys.readouterr().out
    assert code == 0, out
    fs = float(out.split("[photo]")[1].split("=")[1])
    # detected centre and radius (sub-pixel) instead of the exact ones: within 3 %
    assert fs == pytest.approx(F_SIGMA, rel=0.03)
    assert main(["calibrate", str(tmp_path), "--loads", "0.1,0.2", "--config", str(cfg)]) == 2
    assert "3 frames" in capsys.readouterr().err
