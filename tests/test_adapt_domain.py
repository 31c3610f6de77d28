"""Capture-domain options of the generator: default output unchanged, each option real."""

from __future__ import annotations

import numpy as np
import pytest
from _render_hash import pair_sha, sequence_sha

from semarflow_core.errors import InputError
from semarflow_ros.cli import main
from training.synth import CaptureDomain, render_pair, render_sequence

# sha256 of render_pair / render_sequence output computed with the generator *before* the
# capture-domain options existed (semarflow-synth-1): default output must stay byte-identical
# so that the training cache (runs/synth_cache/<version>) and synth-val stay valid.
PAIR_SHA = "d5fe4b61006163f40ee740d8fb1e466fd049ee98162a6f66845ad6f69d64ee42"
PAIR_NOISELESS_SHA = "3205a4c9dd6492643a2b1092ec523ba9f9672b2ffcca7f3999d45d1a908790cb"
SEQ_SHA = "65f6b830c4a44e4415762b5ea189403286d7f16d2f3a8ca0c33f92b8b1ae2304"
SIZE = (48, 96)


def _seq_sha(domain=None) -> str:
    return sequence_sha(render_sequence(5, 3, SIZE, noise=True, with_flow=True, domain=domain))


def test_default_output_is_byte_identical_to_before():
    assert pair_sha(render_pair(7, size=SIZE, noise=True)) == PAIR_SHA
    assert pair_sha(render_pair(1000003, size=SIZE, noise=False)) == PAIR_NOISELESS_SHA
    assert _seq_sha() == SEQ_SHA
    # an explicit default domain is the same as none
    assert pair_sha(render_pair(7, size=SIZE, noise=True, domain=CaptureDomain())) == PAIR_SHA
    assert _seq_sha(CaptureDomain()) == SEQ_SHA


def test_focal_length_scales_flow_and_height_pitch_move_the_horizon():
    base = render_pair(21, size=(64, 192), noise=False)
    tele = render_pair(21, size=(64, 192), noise=False, domain=CaptureDomain(focal_scale=1.5))
    assert tele["meta"]["intrinsics"]["fx"] == pytest.approx(1.5 * base["meta"]["intrinsics"]["fx"])
    assert "domain" in tele["meta"] and "domain" not in base["meta"]
    # a 1.5x lens sees the point of base pixel c + (p - c) / 1.5 at p, moving 1.5x as far
    k = base["meta"]["intrinsics"]
    v, u = np.mgrid[0:64, 0:192]
    ub = np.rint(k["cx"] + (u - k["cx"]) / 1.5).astype(int)
    vb = np.rint(k["cy"] + (v - k["cy"]) / 1.5).astype(int)
    ok = tele["valid_occ"] & base["valid_occ"][vb, ub]
    ratio = (np.linalg.norm(tele["flow_occ"][ok], axis=1)
             / np.maximum(np.linalg.norm(base["flow_occ"][vb, ub][ok], axis=1), 1e-6))
    assert ok.mean() > 0.5 and np.median(ratio) == pytest.approx(1.5, abs=0.02)
    # a camera pitched down sees more road (trainId 0), reaching higher up the image
    down = render_pair(21, size=(64, 192), noise=False, domain=CaptureDomain(pitch_deg=8.0))
    road = [d["sem1"] == 0 for d in (base, down)]
    assert road[1].mean() > 1.5 * road[0].mean()
    assert np.nonzero(road[1])[0].mean() < np.nonzero(road[0])[0].mean() - 3
    high = render_pair(21, size=(64, 192), noise=False, domain=CaptureDomain(camera_height=3.0))
    assert high["meta"]["pose1"]["z"] == pytest.approx(3.0)
    assert not np.array_equal(high["flow_occ"], base["flow_occ"])


def test_colour_cast_exposure_and_dusk_change_only_the_colours():
    base = render_pair(3, size=SIZE, noise=False)
    cast = render_pair(3, size=SIZE, noise=False,
                       domain=CaptureDomain(color_cast=(1.0, 1.0, 0.5), exposure=0.8))
    for k in ("sem1", "flow_occ", "valid_noc"):
        assert np.array_equal(base[k], cast[k])
    mean0, mean1 = base["image1"].reshape(-1, 3).mean(0), cast["image1"].reshape(-1, 3).mean(0)
    assert mean1[2] < 0.6 * mean0[2] and 0.7 * mean0[0] < mean1[0] < 0.9 * mean0[0]
    dusk = render_pair(3, size=SIZE, noise=False, domain=CaptureDomain(dusk=1.0))
    assert np.array_equal(base["flow_occ"], dusk["flow_occ"])
    assert dusk["image1"].mean() < 0.8 * base["image1"].mean()  # darker
    m = dusk["image1"].reshape(-1, 3).mean(0)
    assert m[0] > m[2]  # warm light


def test_bad_domain_values_are_refused():
    with pytest.raises(InputError, match="focal scale"):
        CaptureDomain(focal_scale=0.0)
    with pytest.raises(InputError, match="dusk"):
        CaptureDomain(dusk=2.0)
    assert CaptureDomain.from_dict(CaptureDomain(dusk=0.5).to_dict()) == CaptureDomain(dusk=0.5)


def test_synth_bag_records_the_domain(tmp_path, capsys):
    import json

    from bags.reader import BagReader

    bag = tmp_path / "dusk"
    assert main(["synth", "--bag", str(bag), "--length", "2", "--seed", "4", "--size", "48x96",
                 "--focal-scale", "0.8", "--camera-height", "2.0", "--camera-pitch", "3",
                 "--color-cast", "1.1,1.0,0.9", "--exposure", "0.9", "--dusk", "0.5",
                 "--no-progress"]) == 0
    with BagReader(bag) as r:
        infos = [m.msg for m in r.messages(["/camera/camera_info"])]
        images = [m.msg for m in r.messages(["/camera/image_raw"])]
    assert infos[0].k[0] == pytest.approx(0.8 * 0.58 * 96)
    dom = CaptureDomain(focal_scale=0.8, camera_height=2.0, pitch_deg=3.0,
                        color_cast=(1.1, 1.0, 0.9), exposure=0.9, dusk=0.5)
    ref = next(iter(render_sequence(4, 1, SIZE, domain=dom)))["image"]
    assert np.array_equal(np.frombuffer(images[0].data, np.uint8).reshape(48, 96, 3), ref)
    meta = (bag / "metadata.yaml").read_text()
    assert "capture_domain" in meta and json.dumps(dom.to_dict(), sort_keys=True)[:20] in meta
    capsys.readouterr()
    # the options need --bag, bad values exit 2 with one line
    assert main(["synth", str(tmp_path / "b"), "--pairs", "1", "--dusk", "0.5"]) == 2
    assert "need --bag" in capsys.readouterr().err
    assert main(["synth", "--bag", str(tmp_path / "c"), "--focal-scale", "9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "focal scale" in err[0]
