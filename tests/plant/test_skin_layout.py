"""Skin layouts: counts per segment, taxels on their bodies' surfaces, validation errors."""
import numpy as np
import pytest
import yaml

from plant import allegro_figures as fig
from plant.config import ConfigError
from plant.skin_layout import available_layouts, generate_builtin, load_layout


def test_builtin_layouts_are_listed():
    assert {"paper-384", "xela-368"} <= set(available_layouts())


def test_paper_384_counts():
    layout = load_layout("paper-384")
    assert layout.num_taxels == 384 and layout.num_values == 1152
    assert layout.counts("segments") == {"DP": 96, "MP": 64, "PP1": 64, "PP2": 48, "palm": 112}
    patches = layout.counts("patches")
    assert sum(1 for p, n in patches.items() if p.endswith("_DP") and n == 24) == 4
    assert sum(1 for p, n in patches.items() if p.startswith("palm") and n == 16) == 7
    phalanx = [p for p in patches if not p.endswith("_DP") and not p.startswith("palm")]
    assert len(phalanx) == 11 and all(patches[p] == 16 for p in phalanx)


def test_xela_368_counts():
    layout = load_layout("xela-368")
    assert layout.num_taxels == 368
    patches = layout.counts("patches")
    assert sorted(n for p, n in patches.items() if p.endswith("_DP")) == [30] * 4
    assert sorted(n for p, n in patches.items() if p.startswith("palm")) == [24] * 3
    assert len([p for p in patches if not p.endswith("_DP") and not p.startswith("palm")]) == 11


def test_flat_patch_pitch_is_4_7_mm():
    layout = load_layout("paper-384")
    index = np.flatnonzero(layout.patches == "index_PP1")
    p = layout.positions[index]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p))
    assert d.min(1) == pytest.approx(np.full(len(p), 0.0047), abs=1e-9)


def _analytic_distance(link, p):
    """Signed distance from p (body frame) to the link's primitive, and the outward gradient."""
    if link.shape == "sphere":
        r = np.linalg.norm(p)
        return r - link.size[0], p / r
    q = p - np.array(link.origin)
    half = np.array(link.size) / 2
    outside = np.abs(q) - half
    axis = int(np.argmax(outside))
    grad = np.zeros(3)
    grad[axis] = np.sign(q[axis])
    return float(outside.max()), grad


@pytest.mark.parametrize("name", ["paper-384", "xela-368"])
def test_every_taxel_lies_on_its_body_with_an_outward_normal(name):
    layout = load_layout(name)
    for t in layout.taxels:
        d, grad = _analytic_distance(fig.link(t.body), np.array(t.position))
        assert abs(d) < 5e-4, (t.id, t.body, d)
        assert grad @ np.array(t.normal) > 0.9, (t.id, t.body)
        frame = layout.frames[t.id]
        np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-9)
        assert np.linalg.det(frame) == pytest.approx(1.0)


def test_generated_builtins_equal_shipped_files():
    for name in ("paper-384", "xela-368"):
        generated, shipped = generate_builtin(name), load_layout(name)
        np.testing.assert_allclose(generated.positions, shipped.positions, atol=1e-7)
        np.testing.assert_allclose(generated.normals, shipped.normals, atol=1e-6)
        assert list(generated.bodies) == list(shipped.bodies)
        assert list(generated.segments) == list(shipped.segments)


def _write(tmp_path, doc):
    path = tmp_path / "my-layout.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _user_doc():
    doc = yaml.safe_load(generate_builtin("paper-384").to_yaml())
    doc["name"] = "my-kit"
    doc["taxels"] = doc["taxels"][:40]
    return doc


def test_a_user_layout_file_loads(tmp_path):
    layout = load_layout(_write(tmp_path, _user_doc()))
    assert layout.name == "my-kit" and layout.num_taxels == 40


def test_a_taxel_off_its_body_is_an_error_naming_file_key_and_value(tmp_path):
    doc = _user_doc()
    doc["taxels"][17]["position"] = [0.02, 0.0, 0.01]
    path = _write(tmp_path, doc)
    with pytest.raises(ConfigError) as error:
        load_layout(path)
    message = str(error.value)
    assert str(path) in message and "taxels[17].position" in message and "0.02" in message


def test_an_inward_normal_is_an_error(tmp_path):
    doc = _user_doc()
    doc["taxels"][3]["normal"] = [-v for v in doc["taxels"][3]["normal"]]
    with pytest.raises(ConfigError, match=r"taxels\[3\]\.normal"):
        load_layout(_write(tmp_path, doc))


def test_an_unknown_body_lists_the_known_ones(tmp_path):
    doc = _user_doc()
    doc["taxels"][0]["body"] = "link_99"
    with pytest.raises(ConfigError, match=r"taxels\[0\]\.body: unknown body 'link_99'; known: palm_link"):
        load_layout(_write(tmp_path, doc))


def test_an_unknown_layout_name_lists_the_builtins():
    with pytest.raises(ConfigError, match="paper-384, xela-368"):
        load_layout("paper-999")
