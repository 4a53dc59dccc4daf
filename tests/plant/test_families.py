"""Class families: objects drawn per label class are data plus a seed, inside their class's ranges."""
import pytest

from plant.config import ConfigError
from plant.families import FAMILIES_PATH, catalog_yaml, draw_catalog, load_families
from plant.labels import CLASS_KEYS
from plant.objects import load_catalog


def test_a_draw_is_reproducible_and_seeds_differ():
    a, b, c = draw_catalog(2, 5), draw_catalog(2, 5), draw_catalog(2, 6)
    assert list(a.objects) == list(b.objects) and len(a.objects) == 2 * len(CLASS_KEYS)
    assert all(a.objects[n] == b.objects[n] for n in a.objects)
    assert not any(a.get(n).dims == c.get(m).dims for n, m in zip(a.objects, c.objects))


def test_adding_objects_never_changes_the_others():
    small, large = draw_catalog(1, 3), draw_catalog(3, 3)
    for name, spec in small.objects.items():
        assert large.get(name) == spec


def test_every_drawn_object_is_of_its_class_and_inside_the_ranges():
    families = load_families()
    for spec in draw_catalog(5, 11, families).objects.values():
        weight, softness, slipperiness = spec.label_class.split("-")
        assert spec.name.startswith(spec.label_class)
        lo, hi = getattr(families, weight).mass
        assert lo <= spec.mass <= hi
        lo, hi = getattr(families, slipperiness).friction
        assert lo <= spec.friction <= hi
        lo, hi = getattr(families, softness).hydroelastic_modulus
        assert lo <= spec.hydroelastic_modulus <= hi
        shape = families.shapes[spec.shape]
        intervals = [r for dim in ("radius", "length", "size", "semi_axes") for r in shape.intervals(dim)]
        assert len(intervals) == len(spec.dims)
        assert all(lo <= d <= hi for d, (lo, hi) in zip(spec.dims, intervals))


def test_a_drawn_catalog_is_a_catalog_file_a_user_can_load(tmp_path):
    drawn = draw_catalog(1, 2)
    path = tmp_path / "drawn.yaml"
    path.write_text(catalog_yaml(drawn, "a header"))
    loaded = load_catalog(path)
    assert list(loaded.objects) == list(drawn.objects)
    for name, spec in drawn.objects.items():
        assert loaded.get(name).label_class == spec.label_class
        assert loaded.get(name).mass == pytest.approx(spec.mass, abs=1e-5)


def _replace_section(text: str, section: str, replacement: str) -> str:
    """``text`` (a families YAML) with its top-level ``section`` replaced by ``replacement``."""
    lines, skip = [], False
    for line in text.splitlines():
        if line.startswith(section + ":"):
            skip = True
            continue
        if skip and line.startswith("  "):
            continue
        skip = False
        lines.append(line)
    return "\n".join(lines) + "\n" + replacement


@pytest.mark.parametrize("edit, key", [
    ("light: {mass: [0.05, 0.02]}\n", "light.mass"),
    ("shapes:\n  cone: {weight: 1}\n", "shapes.cone"),
    ("shapes:\n  box: {weight: 1, size: {low: [0.05, 0.08], high: [0.07, 0.14]}}\n", "shapes.box.size"),
])
def test_a_bad_families_file_names_the_key(tmp_path, edit, key):
    path = tmp_path / "families.yaml"
    path.write_text(_replace_section(FAMILIES_PATH.read_text(), edit.split(":")[0], edit))
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_families(path)
