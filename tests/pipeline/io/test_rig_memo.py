"""`pipeline.io.rig_memo`: a rig file parsed once per content and limits, shared read-only;
values derived from a rig computed once per read-only rig, and never for a rig that may change."""

import numpy as np
import pytest

from pipeline.io import rig_memo
from pipeline.io.gltf_export import export_glb
from pipeline.io.inputs import load_asset
from pipeline.io.limits import InputLimits
from pipeline.optimize import ground_vertex_subset
from pipeline.physics.secondary import find_dynamic_regions
from tools.synthetic import make_rig


@pytest.fixture(autouse=True)
def _fresh_memo():
    rig_memo.forget_all()
    yield
    rig_memo.forget_all()


@pytest.fixture(scope="module")
def rig_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "rig.glb"
    export_glb(make_rig("quadruped"), path)
    return path


def test_the_same_bytes_and_limits_give_the_same_rig_once_parsed(rig_file, tmp_path, monkeypatch):
    import pipeline.io.inputs as inputs

    parses = []
    original = inputs.load_asset_bytes
    monkeypatch.setattr(inputs, "load_asset_bytes", lambda data, limits: parses.append(1) or original(data, limits))
    limits = InputLimits()
    first = rig_memo.load_rig_file(rig_file, limits)
    copy = tmp_path / "copy.glb"                # another path, the same bytes: the same rig
    copy.write_bytes(rig_file.read_bytes())
    assert rig_memo.load_rig_file(copy, limits) is first
    assert len(parses) == 1
    # other limits are another reading (a rig within one budget need not be within another)
    other = rig_memo.load_rig_file(rig_file, InputLimits(max_vertices=10 ** 5))
    assert other is not first and len(parses) == 2


def test_a_kept_rig_is_the_file_read_plainly_and_read_only(rig_file):
    kept = rig_memo.load_rig_file(rig_file, InputLimits())
    plain = load_asset(rig_file).rig
    np.testing.assert_array_equal(kept.mesh.vertices, plain.mesh.vertices)
    np.testing.assert_array_equal(kept.skin_weights, plain.skin_weights)
    assert kept.skeleton.names == plain.skeleton.names
    for a in (kept.mesh.vertices, kept.mesh.faces, kept.skin_indices, kept.skin_weights, kept.inverse_bind,
              kept.skeleton.rest_positions):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0


def test_changed_bytes_are_read_again_and_old_rigs_are_let_go(tmp_path):
    limits = InputLimits()
    paths = []
    for i, kind in enumerate(("biped", "quadruped", "flying")):
        paths.append(tmp_path / f"{i}.glb")
        export_glb(make_rig(kind), paths[-1])
    rigs = [rig_memo.load_rig_file(p, limits) for p in paths]
    assert [r.skeleton.num_joints for r in rigs] == [load_asset(p).rig.skeleton.num_joints for p in paths]
    assert len(rig_memo._rigs) == rig_memo.RIGS_KEPT          # the oldest was dropped
    assert rig_memo.load_rig_file(paths[0], limits) is not rigs[0]


def test_derived_values_are_computed_once_per_read_only_rig(rig_file):
    calls = []

    @rig_memo.per_rig
    def lowest(rig, scale=1.0):
        calls.append(1)
        return float(rig.mesh.vertices[:, 1].min()) * scale

    rig = rig_memo.load_rig_file(rig_file, InputLimits())
    expected = float(rig.mesh.vertices[:, 1].min())
    assert lowest(rig) == lowest(rig) == expected
    assert len(calls) == 1
    assert lowest(rig, scale=2.0) == 2 * expected and len(calls) == 2     # other arguments: computed
    # a rig still open to change (made here, arrays writable) is never kept
    fresh = make_rig("biped")
    lowest(fresh)
    fresh.mesh.vertices[:, 1] -= 1.0
    assert lowest(fresh) == pytest.approx(float(fresh.mesh.vertices[:, 1].min()))
    assert len(calls) == 4


def test_the_pipelines_derived_values_match_a_fresh_computation(rig_file):
    rig = rig_memo.load_rig_file(rig_file, InputLimits())
    plain = load_asset(rig_file).rig                  # writable: computed afresh each time
    np.testing.assert_array_equal(ground_vertex_subset(rig, budget=200), ground_vertex_subset(plain, budget=200))
    assert ground_vertex_subset(rig, budget=200) is ground_vertex_subset(rig, budget=200)
    kept, fresh = find_dynamic_regions(rig), find_dynamic_regions(plain)
    assert kept is find_dynamic_regions(rig)
    assert kept.num_dynamic == fresh.num_dynamic > 0
    np.testing.assert_array_equal(kept.vertex_ids, fresh.vertex_ids)
    np.testing.assert_array_equal(kept.edges, fresh.edges)
