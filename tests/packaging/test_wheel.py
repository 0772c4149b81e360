"""What a user installs: the sdist and the wheel built from the checkout, the wheel installed in a fresh
venv, every command run from a folder outside the checkout (where the source tree cannot hide a
missing package file).

The venv reuses the running interpreter's installed dependencies through a ``.pth`` file naming its
site-packages (never the checkout): ``pip install --no-deps`` installs only the wheel. Run by
``.ci/run`` (``python -m pytest -m wheel``); the default test command leaves the ``wheel`` marker out.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.wheel

ROOT = Path(__file__).resolve().parents[2]
#: the package files compared between the source tree and the distributions
SUFFIXES = (".py", ".yaml", ".json", ".safetensors", ".png", ".md")
DEMO = ROOT / "gen2sm" / "assets" / "demo"


def _package_files() -> set[str]:
    return {p.relative_to(ROOT).as_posix() for p in (ROOT / "gen2sm").rglob("*")
            if p.is_file() and p.suffix in SUFFIXES and "__pycache__" not in p.parts}


@pytest.fixture(scope="module")
def dists(tmp_path_factory) -> dict[str, Path]:
    """The sdist and the wheel, built as ``python -m build`` builds them (the wheel from the sdist), and checked by twine."""
    pytest.importorskip("build")
    tmp = tmp_path_factory.mktemp("dists")
    src = tmp / "src"  # a copy, so the build leaves nothing in the checkout
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "gen2sm", src / "gen2sm", ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    out = tmp / "dist"
    built = subprocess.run([sys.executable, "-m", "build", "--outdir", str(out), str(src)], capture_output=True, text=True)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    found = {"wheel": next(out.glob("gen2sm-*.whl")), "sdist": next(out.glob("gen2sm-*.tar.gz"))}
    if shutil.which("twine") or _has_module("twine"):
        checked = subprocess.run([sys.executable, "-m", "twine", "check", "--strict", *map(str, found.values())],
                                 capture_output=True, text=True)
        assert checked.returncode == 0, checked.stdout + checked.stderr
    return found


def _has_module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


@pytest.fixture(scope="module")
def venv(dists, tmp_path_factory) -> dict[str, Path]:
    """A fresh venv holding the wheel (and, through a .pth file, this interpreter's dependencies)."""
    tmp = tmp_path_factory.mktemp("venv")
    env = tmp / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
    python = env / ("Scripts" if os.name == "nt" else "bin") / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "_gen2sm_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    installed = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index",
                                "--quiet", str(dists["wheel"])], capture_output=True, text=True)
    assert installed.returncode == 0, installed.stdout + installed.stderr
    outside = tmp / "work"  # the working folder of every command: not the checkout, nor under it
    outside.mkdir()
    return {"python": python, "gen2sm": python.parent / "gen2sm", "outside": outside, "site": site}


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}
    env.update(HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1", TQDM_DISABLE="1")
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    return env


def _gen2sm(venv, *args: str, timeout: int = 900) -> subprocess.CompletedProcess:
    """``gen2sm ARGS`` of the venv, in the folder outside the checkout."""
    return subprocess.run([str(venv["gen2sm"]), *args], cwd=venv["outside"], capture_output=True, text=True, env=_env(),
                          timeout=timeout)


def _python(venv, code: str, *args: str, timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run([str(venv["python"]), "-c", code, *args], cwd=venv["outside"], capture_output=True, text=True,
                          env=_env(), timeout=timeout)


def test_the_wheel_and_the_sdist_hold_every_package_file(dists):
    expected = _package_files()
    assert "gen2sm/configs/search/stage/sgd.yaml" in expected and "gen2sm/training/recipes/shipped.yaml" in expected
    with zipfile.ZipFile(dists["wheel"]) as z:
        in_wheel = {n for n in z.namelist() if n.startswith("gen2sm/") and n.endswith(SUFFIXES)}
    with tarfile.open(dists["sdist"]) as t:
        prefix = t.getnames()[0].split("/")[0] + "/"
        in_sdist = {n[len(prefix):] for n in t.getnames() if n.startswith(prefix + "gen2sm/") and n.endswith(SUFFIXES)}
    assert in_wheel == expected, {"missing": sorted(expected - in_wheel), "extra": sorted(in_wheel - expected)}
    assert in_sdist == expected, {"missing": sorted(expected - in_sdist), "extra": sorted(in_sdist - expected)}


def test_the_installed_package_is_the_wheel_and_reports_its_version(venv):
    where = _python(venv, "import gen2sm, importlib.metadata as m; print(gen2sm.__file__); print(m.version('gen2sm'))")
    assert where.returncode == 0, where.stderr
    path, version = where.stdout.split()
    assert Path(path).resolve().is_relative_to(venv["site"].resolve())  # not the checkout
    declared = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), flags=re.MULTILINE).group(1)
    assert version == declared
    shown = _gen2sm(venv, "--version")
    assert shown.returncode == 0 and shown.stdout.strip() == f"gen2sm {declared}"


#: composes every preset and every option of every config group (each alone, and with each preset);
#: builds every preset with backbone=tiny_random and the demo preset as it is (its shipped model is in the
#: package); options needing weights are only composed
_COMPOSE_ALL = """
import json
from gen2sm import Gen2SM
from gen2sm.config import CONFIG_DIR, available, compose

from omegaconf import OmegaConf

failures, count = [], 0
presets = available("preset")
groups = sorted(p.name for p in CONFIG_DIR.iterdir() if p.is_dir() and p.name != "preset")
# the groups of the primary config's defaults list are chosen (group=option); the others are added (+group=option)
chosen = {next(iter(d)) for d in OmegaConf.load(CONFIG_DIR / "gen2sm.yaml").defaults if not isinstance(d, str)}
for preset in [None, *presets]:
    for group in groups:
        for option in available(group):
            count += 1
            try:
                compose(preset, [f"{'' if group in chosen else '+'}{group}={option}"])
            except ValueError as exc:
                failures.append([preset, f"{group}={option}", str(exc)])
built = []
for preset in presets:
    Gen2SM.from_config(preset, [] if preset == "demo" else ["backbone=tiny_random"])
    built.append(preset)
print(json.dumps({"failures": failures, "composed": count, "groups": groups, "built": built}))
"""


def test_every_preset_and_every_group_option_composes_on_the_wheel(venv):
    done = _python(venv, _COMPOSE_ALL)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert {"backbone", "generator", "score", "search", "elevation", "roll", "initializer", "masker", "matcher",
            "protocol"} <= set(result["groups"])
    assert result["built"] == ["demo", "fast", "light", "paper"] and result["composed"] > 100
    # a score without pose gradients with a search that has a gradient stage is refused on purpose (gen2sm.config)
    unexpected = [f for f in result["failures"] if "has no gradient in the pose" not in f[2]]
    assert not unexpected, unexpected


#: cost overrides: the tiny random model at its smallest settings (its poses are meaningless)
_CHEAP = ["n_views=2", "n_samples=1", "n_samples_refine=1", "elevation.repeats=1", "elevation.steps=2", "--quiet"]
_GENERATION_STEPS = {"backbone": "generator.generation.steps=2", "zero123plus_tiny_random": "generator.steps=2",
                     "sv3d_tiny_random": "generator.steps=2"}


def test_prepare_and_estimate_run_with_the_default_preset(venv):
    cheap = ["backbone=tiny_random", *_CHEAP[:3], _GENERATION_STEPS["backbone"], "--quiet"]
    prepared = _gen2sm(venv, "prepare", str(DEMO / "reference.png"), "state", "--json", "--ref-elevation", "30", *cheap)
    assert prepared.returncode == 0, prepared.stderr[-3000:]
    out = json.loads(prepared.stdout)  # stdout is one JSON object
    assert out["elevation"] == 30.0 and len(out["views"]) == 2 and (venv["outside"] / "state" / "state.json").is_file()
    estimated = _gen2sm(venv, "estimate", "state", str(DEMO / "query.png"), "--json", *cheap)
    assert estimated.returncode == 0, estimated.stderr[-3000:]
    pose = json.loads(estimated.stdout)
    assert set(pose) >= {"elevation", "azimuth", "rotation", "rows"} and pose["rows"] > 0


def _split(example: str) -> tuple[str, list[str], list[str]]:
    """``(command, arguments, overrides)`` of an example line."""
    words = shlex.split(example)[1:]
    overrides = [w for w in words[1:] if "=" in w and not w.startswith("-")]
    return words[0], [w for w in words[1:] if w not in overrides], overrides


def _option(args: list[str], name: str, default: str | None = None) -> str | None:
    return args[args.index(name) + 1] if name in args else default


def _composition(command: str, args: list[str], overrides: list[str]) -> list:
    """What the command composes for an example: ``["hydra", config, overrides]`` or ``["train", recipe, overrides]``."""
    if command == "train":
        return ["train", args[0], overrides]
    extra = []
    if command == "elevation" and not any(o.startswith("elevation=") for o in overrides):
        extra = ["elevation=one2345"]
    if command == "eval" and _option(args, "--method"):
        extra = [f"initializer={_option(args, '--method')}"]
    if command == "eval" and _option(args, "--protocol"):
        extra = ["__protocol__"]
    return ["hydra", _option(args, "--config", "paper"), [*extra, *overrides]]


_COMPOSE_EXAMPLES = """
import json, sys
from gen2sm.config import compose
from gen2sm.eval.protocol import get_protocol
from gen2sm.training.train import load_config

failures = []
for kind, name, overrides in json.loads(sys.argv[1]):
    try:
        if kind == "train":
            load_config(name, overrides)
        else:
            if "__protocol__" in overrides:
                overrides = [*get_protocol("paper").overrides, *[o for o in overrides if o != "__protocol__"]]
            compose(name, overrides)
    except ValueError as exc:
        failures.append([kind, name, overrides, str(exc)])
print(json.dumps(failures))
"""


def test_every_help_example_composes_on_the_wheel(venv):
    from gen2sm.cli import EXAMPLES

    from gen2sm.cli import _OVERRIDES_EPILOG

    compositions = [_composition(*_split(line)) for lines in EXAMPLES.values() for line in lines
                    if _split(line)[0] in ("estimate", "prepare", "elevation", "eval", "train")]
    assert len(compositions) >= 10
    epilog = re.findall(r"\b[a-z_][a-z0-9_.]*=[a-z0-9_]+\b", _OVERRIDES_EPILOG)  # the overrides' help text composes too
    assert "search=cma_sgd" in epilog
    compositions.append(["hydra", "paper", epilog])
    done = _python(venv, _COMPOSE_EXAMPLES, json.dumps(compositions))
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == []


def _runnable(command: str, args: list[str], overrides: list[str]) -> list[str]:
    """An example with the tiny random model substituted for weights, the demo pair for its images, and cost overrides
    (the elevation estimator's only where it runs: without ``--ref-elevation``, or for ``gen2sm elevation``)."""
    files = {"ref.png": str(DEMO / "reference.png"), "query.png": str(DEMO / "query.png")}
    kept = [o for o in overrides if not o.startswith(("backbone", "generator.path"))]
    generator = "backbone"
    for i, o in enumerate(kept):
        if o.startswith("generator="):
            generator = o.split("=", 1)[1] + "_tiny_random"
            kept[i] = f"generator={generator}"
    cheap = [c for c in _CHEAP if not c.startswith("elevation.") or command == "elevation" or "--ref-elevation" not in args]
    if command == "estimate" and args[0] == "prepared":  # a prepared folder: its elevation is known
        cheap = [c for c in cheap if not c.startswith("elevation.")]
    return [*(files.get(a, a) for a in args), "backbone=tiny_random", *kept, *cheap, _GENERATION_STEPS[generator]]


def test_the_estimate_prepare_and_elevation_examples_run_on_the_wheel(venv):
    from gen2sm.cli import EXAMPLES

    ran = []
    for command in ("prepare", "estimate", "elevation"):  # prepare first: an estimate example reads its folder
        for line in EXAMPLES[command]:
            _, args, overrides = _split(line)
            argv = [command, *_runnable(command, args, overrides)]
            done = _gen2sm(venv, *argv)
            assert done.returncode == 0, (line, argv, done.stderr[-3000:])
            assert "Traceback" not in done.stderr
            if "--json" in argv:
                json.loads(done.stdout)
            ran.append(line)
    assert (venv["outside"] / "views" / "views.json").is_file()  # --export-views
    assert len(ran) == sum(len(EXAMPLES[c]) for c in ("prepare", "estimate", "elevation"))


def test_the_training_recipes_resolve_against_the_installed_package(venv):
    done = _python(venv, "from gen2sm.training.train import load_config; print(load_config('shipped').init_from)")
    assert done.returncode == 0, done.stderr
    assert Path(done.stdout.strip()).resolve().is_relative_to(venv["site"].resolve())
    assert (Path(done.stdout.strip()) / "unet" / "config.json").is_file()
    shown = _gen2sm(venv, "train", "--help")
    assert shown.returncode == 0 and "shipped, shipped_warp" in " ".join(shown.stdout.split())


@pytest.mark.slow
def test_the_demo_runs_from_the_wheel(venv):
    done = _gen2sm(venv, "demo", "--out", "demo", "--quiet", timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads((venv["outside"] / "demo" / "result.json").read_text())
    assert (venv["outside"] / "demo" / "demo.png").stat().st_size > 10_000
    assert 0.0 <= result["rotation_error_deg"] <= 180.0 and result["baselines"]["no_change"] > 0
    assert "rotation error" in done.stdout and "baselines" in done.stdout
