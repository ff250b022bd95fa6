"""The one list of keys: `simulate`'s signature, its docstring and the stub
of `_core` hold exactly the keys of `_core.keys()` (the library's list), and
their generated sections are what scripts/gen-python-keys writes now."""

import ast
import importlib.machinery
import importlib.util
import inspect
import pathlib
import re
import typing

import pytest

import massmuscle
from massmuscle import _core

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "gen-python-keys"
INSTALLED = pathlib.Path(massmuscle.__file__).resolve().parent
SOURCE = ROOT / "python" / "massmuscle"
# Not keys: the other arguments of `simulate`.
EXTRA = {"config", "record", "t_eval", "strict"}

KEYS = _core.keys()
NAMES = [k["python_name"] for k in KEYS]


def gen():
    if not SCRIPT.is_file():
        pytest.skip("scripts/gen-python-keys is not here (installed package only)")
    loader = importlib.machinery.SourceFileLoader("gen_python_keys", str(SCRIPT))
    spec = importlib.util.spec_from_loader("gen_python_keys", loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def package_dirs():
    dirs = [INSTALLED]
    if SOURCE.is_dir() and SOURCE.resolve() != INSTALLED:
        dirs.append(SOURCE)
    return dirs


def drift(found, keys=KEYS):
    """(missing, surplus): the keys not in `found`, the names of `found`
    that are not keys."""
    names = {k["python_name"] for k in keys}
    found = set(found)
    return sorted(names - found), sorted(found - names)


# ---- what each place lists

def signature_keys(func):
    params = inspect.signature(func).parameters.values()
    return [p.name for p in params if p.kind is not inspect.Parameter.VAR_KEYWORD and p.name not in EXTRA]


def docstring_entries(doc):
    """name -> text of the entries of the ``Args:`` section."""
    lines = inspect.cleandoc(doc).splitlines()
    start = lines.index("Args:") + 1
    entries, name = {}, None
    for line in lines[start:]:
        if not line.strip():
            break
        m = re.match(r"^    (\w+): (.*)$", line)
        if m:
            name = m.group(1)
            assert name not in entries, f"{name} documented twice"
            entries[name] = m.group(2)
        else:
            assert name and line.startswith(" " * 8), f"unexpected line in Args: {line!r}"
            entries[name] += " " + line.strip()
    return entries


def stub_keys(text):
    """name -> annotation (an ast node) of the SimulationKeys TypedDict."""
    tree = ast.parse(text)
    (cls,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "SimulationKeys"]
    out = {}
    for node in cls.body:
        if isinstance(node, ast.AnnAssign):
            assert node.target.id not in out, f"{node.target.id} twice in the stub"
            out[node.target.id] = node.annotation
    return out


def stub_function(text, name):
    tree = ast.parse(text)
    (func,) = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name]
    return func


# ---- the tests

def test_keys_come_from_the_library_with_every_field():
    assert len(KEYS) >= 45
    fields = {"name", "python_name", "python_type", "unit", "default", "range", "group", "doc"}
    for k in KEYS:
        assert set(k) == fields and all(isinstance(v, str) and v for v in k.values()), k
        assert k["python_name"] == k["name"].replace("-", "_") and k["python_name"].isidentifier()
    assert len(set(NAMES)) == len(NAMES)
    assert {"t_end", "excitation", "activation_weights", "mass_profile", "damping"} <= set(NAMES)
    assert massmuscle.keys() == KEYS


def test_simulate_signature_has_exactly_the_keys():
    names = signature_keys(massmuscle.simulate)
    assert drift(names) == ([], []), "missing, surplus in simulate(); run scripts/gen-python-keys"
    assert names == NAMES, "keys out of the library's order"
    params = inspect.signature(massmuscle.simulate).parameters
    hints = typing.get_type_hints(massmuscle.simulate)  # every annotation resolves
    for k in KEYS:
        p = params[k["python_name"]]
        assert p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is None
        expected = ast.parse(gen().annotation(k), mode="eval").body
        assert ast.dump(ast.parse(p.annotation, mode="eval").body) == ast.dump(expected), k["python_name"]
        assert hints[k["python_name"]] is not None
    assert params["record"].default is True


def test_simulate_docstring_documents_exactly_the_keys_with_unit_default_and_range():
    entries = docstring_entries(massmuscle.simulate.__doc__)
    assert drift(set(entries) - EXTRA) == ([], []), "missing, surplus in the docstring"
    assert EXTRA <= set(entries)
    g = gen()
    for k in KEYS:
        text = entries[k["python_name"]]
        assert "Unit: " in text and "Default: " in text and "Allowed: " in text, text
        assert text == g.describe(k, KEYS), k["python_name"]


@pytest.mark.parametrize("folder", package_dirs(), ids=str)
def test_stub_lists_exactly_the_keys_with_their_types(folder):
    text = (folder / "_core.pyi").read_text(encoding="utf-8")
    found = stub_keys(text)
    assert drift(found) == ([], []), "missing, surplus in _core.pyi; run scripts/gen-python-keys"
    for k in KEYS:
        expected = ast.parse(gen().annotation(k), mode="eval").body
        assert ast.dump(found[k["python_name"]]) == ast.dump(expected), k["python_name"]
    sim = stub_function(text, "simulate")
    assert [a.arg for a in sim.args.args] == ["config", "record", "t_eval"]
    assert stub_function(text, "keys") is not None


def test_the_drift_checks_catch_a_missing_and_a_surplus_key():
    fake = KEYS + [dict(KEYS[0], name="new-key", python_name="new_key")]
    assert drift(signature_keys(massmuscle.simulate), fake) == (["new_key"], [])
    assert drift(docstring_entries(massmuscle.simulate.__doc__).keys() - EXTRA, KEYS[1:]) == ([], [KEYS[0]["python_name"]])
    assert drift(stub_keys((INSTALLED / "_core.pyi").read_text(encoding="utf-8")), fake) == (["new_key"], [])


@pytest.mark.parametrize("folder", package_dirs(), ids=str)
def test_generated_sections_are_what_the_script_writes_now(folder):
    g = gen()
    for name in ["__init__.py", "_core.pyi"]:
        path = folder / name
        assert path.read_text(encoding="utf-8") == g.generated(path, KEYS), \
            f"{path} is stale: run scripts/gen-python-keys (then reinstall the package)"


def test_the_script_sees_the_same_keys():
    assert gen().load_keys() == KEYS
