"""Static checks of the source: no eval/exec, no unsafe YAML or pickle loading."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for d in ("sim", "cslam", "scripts") for p in (ROOT / d).rglob("*.py"))


def _calls(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else (
                f"{getattr(f.value, 'id', getattr(f.value, 'attr', '?'))}.{f.attr}" if isinstance(f, ast.Attribute) else "?")
            yield name, node


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_unsafe_calls(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for name, node in _calls(tree):
        where = f"{path.relative_to(ROOT)}:{node.lineno}"
        assert name not in ("eval", "exec"), f"{where}: {name}()"
        assert name not in ("yaml.load", "yaml.unsafe_load", "pickle.load", "pickle.loads"), f"{where}: {name}()"
        kw = {k.arg: k.value for k in node.keywords}
        if name == "torch.load":
            v = kw.get("weights_only")
            assert isinstance(v, ast.Constant) and v.value is True, f"{where}: torch.load without weights_only=True"
        if name in ("np.load", "numpy.load") and "allow_pickle" in kw:
            v = kw["allow_pickle"]
            assert isinstance(v, ast.Constant) and v.value is False, f"{where}: np.load(allow_pickle=...)"


def test_the_check_sees_the_sources():
    assert len(SOURCES) > 50
    assert any(p.name == "io.py" and p.parent.name == "ann" for p in SOURCES)  # where torch.load lives
