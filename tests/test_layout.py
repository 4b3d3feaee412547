"""The design card's promises about the layout: flat concept files, each copyable alone.

A concept file may import only what its docstring allows: ppo.py and discriminator.py torch
+ the standard library, motion_data.py numpy (+ torch; its `check` clip_physics),
clip_physics.py numpy and motion_data, env_aow.py adds pybullet, motion_data (for the one phi
definition) and robustness.py (Sec. III-C's parts: numpy, pybullet, aow_config),
style_fidelity.py numpy, torch and motion_data (the clips it scores against), evaluate.py
env_aow, ppo, motion_data, style_fidelity and figures (not multiamp; viewer.py for play and
fig5), viewer.py pybullet, PIL and evaluate, figures.py numpy, matplotlib, PIL and aow_config
(Table II's terms), multiamp.py wires them all.
"""
import ast
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
THIRD_PARTY = {
    "ppo.py": {"torch"},
    "discriminator.py": {"torch"},
    "motion_data.py": {"numpy", "torch", "clip_physics"},
    "clip_physics.py": {"numpy", "motion_data"},
    "env_aow.py": {"numpy", "torch", "pybullet", "pybullet_data", "motion_data", "workers", "aow_config", "robustness"},
    "robustness.py": {"numpy", "pybullet", "aow_config"},
    "aow_config.py": {"numpy", "motion_data"},
    "train_config.py": {"torch", "ppo", "discriminator", "motion_data", "aow_config"},
    "run_files.py": {"numpy", "torch", "ppo", "train_config"},
    "workers.py": {"numpy"},
    "evaluate.py": {"numpy", "torch", "onnx", "env_aow", "ppo", "motion_data", "style_fidelity", "figures",
                    "viewer"},
    "viewer.py": {"numpy", "torch", "pybullet", "PIL", "env_aow", "figures", "evaluate"},
    "figures.py": {"numpy", "matplotlib", "PIL", "aow_config"},
    "style_fidelity.py": {"numpy", "torch", "motion_data"},
    "multiamp.py": {"numpy", "torch", "tqdm", "env_aow", "aow_config", "train_config", "run_files", "ppo", "discriminator", "motion_data",
                    "evaluate"},
}


def imported_modules(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            mods.add(node.module.split(".")[0])
    return mods


@pytest.mark.parametrize("name", sorted(THIRD_PARTY))
def test_concept_file_imports_only_what_it_allows(name):
    path = ROOT / name
    if not path.exists():
        pytest.skip(f"{name} not written yet")
    extra = imported_modules(path) - set(sys.stdlib_module_names) - {"__future__"} - THIRD_PARTY[name]
    assert not extra, f"{name} imports {sorted(extra)}; a concept file must be copyable alone"


@pytest.mark.parametrize("name", sorted(THIRD_PARTY))
def test_concept_file_opens_with_a_docstring_citing_the_paper(name):
    path = ROOT / name
    if not path.exists():
        pytest.skip(f"{name} not written yet")
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    assert len(doc) > 200, f"{name}: the module docstring should say what it implements"
    assert "Sec." in doc or "Eq." in doc, f"{name}: the docstring should cite the paper's sections"


def test_layout_is_flat():
    # The card's top level; no package folder, no src/.
    for name in ("Makefile", "requirements.txt", "README.md", "robot", "data", "tests"):
        assert (ROOT / name).exists(), name
    assert not (ROOT / "src").exists()
    assert not (ROOT / "multiamp").is_dir()
