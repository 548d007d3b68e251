"""The reference figures: `write_reference_figures` writes every file README shows, from the
packaged artifacts, and its numbers are the packaged ones."""
import base64
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_REPLAY_BYTES = 1_000_000

pytestmark = pytest.mark.slow  # two 100-step walks and the figures: about 40 s on 2 cores


def _readme_figures():
    """``figures/...`` files README names (not ``out/figures/...``, which a run writes)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return sorted(set(re.findall(r"(?<![\w/.])figures/([\w.-]+\.(?:png|html))", text)))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    from walkbmi.viz.reference import write_reference_figures

    out = tmp_path_factory.mktemp("figures")
    return out, write_reference_figures(out)


def test_readme_names_every_written_figure_and_each_is_written(written):
    out, summary = written
    named = _readme_figures()
    files = {Path(p).name for p in summary["files"].values()}
    assert len(named) >= 7, named
    assert set(named) == files
    for name in named:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name


def test_committed_figures_folder_has_the_same_files(written):
    _, summary = written
    committed = {p.name for p in (ROOT / "figures").iterdir() if p.suffix in (".png", ".html")}
    assert committed == {Path(p).name for p in summary["files"].values()}


def test_pngs_are_valid_images(written):
    from PIL import Image

    out, summary = written
    for path in map(Path, summary["files"].values()):
        if path.suffix != ".png":
            continue
        assert path.read_bytes()[:8] == PNG_SIGNATURE, path
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            w, h = im.size
            pixels = np.asarray(im.convert("L"))
        assert 300 <= w <= 2000 and 250 <= h <= 1500, (path.name, im.size)
        assert pixels.std() > 5, path.name  # not a blank canvas


def test_replay_page_is_small_offline_and_animated(written):
    import umsgpack

    _, summary = written
    page = Path(summary["files"]["replay"])
    assert page.stat().st_size == summary["replay_bytes"] <= MAX_REPLAY_BYTES
    html = page.read_text(encoding="utf-8")
    assert "new MeshCat.Viewer(" in html
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?https?://""", html, re.I)
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1
    keys = anims[0]["animations"][0]["clip"]["tracks"][0]["keys"]
    assert len(keys) == summary["replay_frames"] >= 5 * summary["replay_steps"]  # >= 5 a step
    # the page says what the walk is and whether it is admissible
    assert f"steps 0-{summary['replay_steps'] - 1}" in html
    assert f"{summary['contact']} contacts" in html


def test_numbers_are_the_packaged_ones(written):
    from walkbmi.bmi.iteration import BMIHistory
    from walkbmi.control.xifile import default_bmi_history_path

    _, summary = written
    hist = BMIHistory.load(default_bmi_history_path())
    assert summary["rho_bmi"] == [float(r) for r in hist.rho]
    assert summary["rho_predicted_bmi"] == [float(r) for r in hist.rho_predicted]
    # rho(A) recomputed at the packaged xi* and at xi0 is the history's first and last iterate
    np.testing.assert_allclose(summary["rho_xi_star"], hist.rho[-1], rtol=1e-9)
    np.testing.assert_allclose(summary["rho_xi0"], hist.rho[0], rtol=1e-9)
    for tag in ("xi_star", "xi0"):
        assert summary[f"status_{tag}"] == "completed" and summary[f"steps_{tag}"] == 100
        # the figures label inadmissible walks as such
        assert ("NOT admissible" in summary[f"admissibility_{tag}"]) == bool(
            summary[f"violating_steps_{tag}"])
    assert summary["final_distance_xi_star"] < 1e-6 < summary["final_distance_xi0"]


def test_bad_replay_steps_is_refused(tmp_path):
    from walkbmi.viz.reference import write_reference_figures

    with pytest.raises(ValueError, match="replay_steps"):
        write_reference_figures(tmp_path, replay_steps=0)
