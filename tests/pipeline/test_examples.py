"""The bundled example drawings: present, reproducible, line drawings (not silhouettes), loadable."""

from __future__ import annotations

import csv
import importlib.util
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage as ndi

from pipeline.shape.image_io import load_image
from pipeline.shape.silhouette import mask_iou, silhouette_from_rgba

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DRAWINGS = sorted((EXAMPLES / "drawings").glob("*.png"))


def generator():
    spec = importlib.util.spec_from_file_location("make_drawings", EXAMPLES / "make_drawings.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_drawings", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def paper_light(rgb: np.ndarray) -> np.ndarray:
    """(H, W) brightness of the bare paper: strokes removed by a max filter, light kept."""
    return ndi.gaussian_filter(ndi.maximum_filter(rgb.astype(np.float64).mean(-1), 31), 15)


def ink_and_shape(rgb: np.ndarray, paper: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Independent of the pipeline: ink = clearly darker than the paper there; shape = ink with
    its enclosed regions filled."""
    paper = paper_light(rgb) if paper is None else paper
    ink = rgb.astype(np.float64).mean(-1) < 0.8 * paper
    shape = ndi.binary_fill_holes(ndi.binary_closing(ink, iterations=4))
    return ink, shape


def test_gallery_covers_every_kind_with_prompts():
    make = generator()
    names = [p.stem for p in DRAWINGS]
    assert len(names) >= 12 and sorted(make.DRAWINGS) == names
    assert set(make.KINDS.values()) >= {"biped", "quadruped", "flying", "aquatic", "non-living",
                                         "many-limbed"}
    with open(EXAMPLES / "prompts.tsv", newline="") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    assert all(r["prompt"].strip() for r in rows)
    per_drawing = Counter(r["drawing"] for r in rows)
    assert set(per_drawing) == set(names)
    assert all(2 <= n <= 3 for n in per_drawing.values()), per_drawing


@pytest.mark.parametrize("path", DRAWINGS, ids=lambda p: p.stem)
def test_drawing_is_a_small_line_drawing_on_paper(path):
    assert path.stat().st_size < 300_000
    rgba = load_image(path)
    h, w = rgba.shape[:2]
    assert max(h, w) <= 1024 and (rgba[..., 3] == 255).all()
    ink, shape = ink_and_shape(rgba[..., :3])
    # Strokes cover a few percent of the figure; a filled silhouette would cover all of it.
    assert 0.03 < shape.mean() < 0.6
    assert ink.sum() / shape.sum() < 0.3
    # The paper is not flat white: light falls off unevenly across the sheet.
    paper = rgba[..., :3][~ndi.binary_dilation(shape, iterations=10)].mean(-1)
    assert paper.max() < 255 and np.percentile(paper, 98) - np.percentile(paper, 2) > 8


def test_ink_ratio_tells_a_filled_silhouette_apart():
    rgb = load_image(EXAMPLES / "drawings" / "dog.png")[..., :3].copy()
    paper = paper_light(rgb)
    _, shape = ink_and_shape(rgb, paper)
    rgb[shape] = 30
    ink, filled = ink_and_shape(rgb, paper)
    assert ink.sum() / filled.sum() > 0.9


@pytest.mark.slow
def test_pipeline_silhouette_matches_the_drawn_shape():
    make = generator()
    for path in DRAWINGS:
        truth = np.asarray(make.DRAWINGS[path.stem]().mask.resize((make.W, make.H), Image.BILINEAR)) > 127
        found = silhouette_from_rgba(load_image(path))
        # The chair's rails enclose paper, which any line-drawing fill counts as inside.
        assert mask_iou(found, truth) > (0.5 if path.stem == "chair" else 0.7), path.stem


def test_generator_reproduces_the_committed_png():
    make = generator()
    fresh = np.asarray(make.render_png(make.DRAWINGS["fish"]()).convert("RGB"))
    committed = np.asarray(Image.open(EXAMPLES / "drawings" / "fish.png").convert("RGB"))
    np.testing.assert_array_equal(fresh, committed)


def test_eval_cases_from_the_bundled_prompts():
    from tools.evaluate import read_cases

    cases = read_cases(EXAMPLES / "drawings", EXAMPLES / "prompts.tsv", only=("dog", "octopus"))
    assert [c.name for c in cases] == ["dog-1", "dog-2", "dog-3", "octopus-1", "octopus-2", "octopus-3"]
    assert cases[0].prompt == "a dog running happily" and cases[0].input_path.name == "dog.png"
    assert {c.kind for c in cases} == {"quadruped", "many-limbed"}


def test_eval_tables_average_per_morphology_and_over_the_same_cases(tmp_path):
    from tools.evaluate import Case, CaseResult, markdown_report, write_outputs

    def result(name, variant, morph, mld, error=None):
        case = Case(name, Path(f"{name}.png"), "a prompt")
        return CaseResult(case, variant, tmp_path, report={"morphology": morph, "action": "walk"},
                          metrics={"mld": mld}, error=error)

    results = [result("a", "full", "biped", 1.0), result("b", "full", "biped", 3.0),
               result("c", "full", "aquatic", 5.0),
               result("a", "no_physics", "biped", 2.0), result("b", "no_physics", "biped", 6.0),
               result("c", "no_physics", "aquatic", 0.0, error="boom")]
    md = markdown_report(results, [])
    lines = md.splitlines()
    biped = next(l for l in lines if l.startswith("| biped |"))
    assert biped.split(" | ")[1:4] == ["2", "—", "2"]        # 2 cases; T2VA blank; MLD mean 2
    full = next(l for l in lines if l.startswith("| full method |"))
    no_phys = next(l for l in lines if l.startswith("| w/o physics"))
    # Case c failed in one variant, so the ablation averages a and b only: (1+3)/2 and (2+6)/2.
    assert full.split(" | ")[1:4] == ["2", "—", "2"]
    assert no_phys.split(" | ")[1:4] == ["2", "—", "4"]
    assert "c / no_physics: boom" in md
    csv_path, _ = write_outputs(results, tmp_path, [])
    assert len(csv_path.read_text().splitlines()) == 1 + len(results)


def test_gallery_checks_against_the_targets(tmp_path):
    from tools.gallery import Entry, apply_checks, write_index
    from pipeline.io.video import write_mp4

    frames = [np.full((32, 32, 3), 40 * i, np.uint8) for i in range(6)]
    write_mp4(frames, tmp_path / "preview.mp4", fps=12)
    report = {"morphology": "biped", "action": "walk", "frames": 6, "action_detail": {"cyclic": True},
              "metrics": {"penetration_max": 0.004, "loop_seam_error": 2e-3}}
    good = Entry("kid-1", "kid.png", "a kid walking", "biped", ".")
    apply_checks(good, report, tmp_path)
    assert good.mp4_frames == 6
    assert good.checks == {"feet on the ground": True, "seamless loop": False, "MP4 decodes": True}
    assert not good.passed()
    report["metrics"] = {"penetration_max": 0.02, "loop_seam_error": 2e-3}
    report["frames"], report["action_detail"]["cyclic"] = 7, False   # a jump need not loop
    bad = Entry("kid-2", "kid.png", "a kid jumping", "biped", ".")
    apply_checks(bad, report, tmp_path)
    assert bad.checks == {"feet on the ground": False, "seamless loop": None, "MP4 decodes": False}
    page = write_index([good, bad], tmp_path, EXAMPLES / "drawings").read_text()
    assert page.count('class="card fail"') == 2 and "a kid jumping" in page
