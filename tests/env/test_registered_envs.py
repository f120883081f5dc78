"""Every registered id passes Gymnasium's check_env (dataset ids on generated trees in tmp_path)."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from PIL import Image

import placebench
from placebench.datasets.manifest import get_manifest
from placebench.env.core import PlaceRecognitionEnv
from placebench.env.registration import ENV_KWARGS, ENVIRONMENTS, env_ids
from placebench.errors import UnknownNameError

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


# --- minimal generated copies of each dataset ---------------------------------------------------------
def _image(path: Path, value: int, size=(6, 8)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.full((*size, 3), value % 256, dtype=np.uint8)
    arr[0, 0, 1] = value // 256
    Image.fromarray(arr).save(path, format="PNG")  # the loaders decode by content, whatever the suffix
    return path


def gardens_point_tree(tmp: Path) -> dict:
    m = get_manifest("gardens_point")
    for t in m.traverses[:2]:  # day_left (query) and day_right (database), the defaults
        for i in range(t.count):
            _image(tmp / t.folder / t.pattern.format(index=i), i)
    return {"root": str(tmp)}


def west_lake_tree(tmp: Path) -> dict:
    m = get_manifest("west_lake")
    route = m.routes[0]  # the default route
    n_db, n_q = m.traverse(route.database).count, m.traverse(route.query).count
    rows = ["traverse,file,match,scenes"]
    for j in range(n_db):
        _image(tmp / route.name / "database" / f"db{j:03d}.png", j)
        rows.append(f"database,db{j:03d}.png,,{'park' if j % 2 else 'street'}")
    for q in range(n_q):
        _image(tmp / route.name / "query" / f"q{q:03d}.png", q)
        rows.append(f"query,q{q:03d}.png,{'' if q == 0 else f'db{q * n_db // n_q:03d}.png'},street")
    (tmp / route.labels).write_text("\n".join(rows) + "\n")
    return {"root": str(tmp)}


def _pittsburgh_tree(tmp: Path, name: str) -> dict:
    """A dbStruct .mat whose entries all name one database and one query image (counts as the manifest's)."""
    from placebench.datasets.netvlad_mat import write_dbstruct

    split = get_manifest(name).split("test")
    _image(tmp / split.database_folder / "db.png", 1)
    _image(tmp / split.query_folder / "q.png", 2)
    rng = np.random.default_rng(0)
    (tmp / split.mat).parent.mkdir(parents=True, exist_ok=True)
    write_dbstruct(tmp / split.mat, which_set="test", db_images=["db.png"] * split.n_db,
                   utm_db=rng.uniform(0, 2000, (split.n_db, 2)), q_images=["q.png"] * split.n_queries,
                   utm_q=rng.uniform(0, 2000, (split.n_queries, 2)))
    return {"root": str(tmp), "split": "test"}


def vprbench_tree(tmp: Path) -> dict:
    for i in range(10):
        _image(tmp / "query" / f"{i}.png", i)
        _image(tmp / "ref" / f"{i}.png", i + 100)
    gt = np.empty((10, 2), dtype=object)
    for i in range(10):
        gt[i, 0], gt[i, 1] = i, ([i] if i < 8 else [])
    np.save(tmp / "ground_truth_new.npy", gt, allow_pickle=True)
    return {"root": str(tmp)}


TREES = {
    "placebench/Synthetic-v0": lambda tmp: {"num_frames": 12, "image_size": (24, 32)},
    "placebench/GardensPoint-v0": gardens_point_tree,
    "placebench/Pittsburgh30k-v0": lambda tmp: _pittsburgh_tree(tmp, "pittsburgh30k"),
    "placebench/Pittsburgh250k-v0": lambda tmp: _pittsburgh_tree(tmp, "pittsburgh250k"),
    "placebench/WestLake-v0": west_lake_tree,
    "placebench/VPRBench-v0": vprbench_tree,
}


def test_every_registered_id_has_a_test_tree():
    assert set(TREES) == set(env_ids()) == {spec["id"] for spec in ENVIRONMENTS}
    assert all(i in gymnasium.registry for i in env_ids())


#: ids whose (full-size) loaders take seconds per make: one check_env without the re-makes of the render and
#: close checks in the default suite; Pittsburgh250k (92k images listed: ~9 s per make) only with -m slow
HEAVY = {"placebench/Pittsburgh30k-v0"}
SLOW = {"placebench/Pittsburgh250k-v0"}


@pytest.mark.parametrize("env_id", [pytest.param(i, marks=pytest.mark.slow) if i in SLOW else i for i in sorted(TREES)])
def test_check_env_passes_for_every_registered_id(env_id, tmp_path):
    kwargs = TREES[env_id](tmp_path)
    env = gymnasium.make(env_id, **kwargs)
    try:
        core = env.unwrapped
        assert isinstance(core, PlaceRecognitionEnv)
        light = env_id in HEAVY | SLOW
        # core.spec is set by make, so the rgb_array mode is checked through the registry too
        check_env(core, skip_render_check=light, skip_close_check=light)
        if not light:
            check_env(gymnasium.make(env_id, protocol="random-starts", **kwargs).unwrapped)
    finally:
        env.close()


def test_pittsburgh250k_id_loads_pittsburgh250k(tmp_path):
    """The cheap half of the slow check: the id reaches the right dataset and its root check."""
    from placebench.errors import DatasetNotFoundError

    with pytest.raises(DatasetNotFoundError, match=r"pitts250k_test\.mat"):
        gymnasium.make("placebench/Pittsburgh250k-v0", root=str(tmp_path))


def test_dataset_ids_pass_dataset_options_and_env_options_apart(tmp_path):
    kwargs = gardens_point_tree(tmp_path)
    env = gymnasium.make("placebench/GardensPoint-v0", tolerance=2, image_size=(10, 12), ranking_k=5, **kwargs)
    core = env.unwrapped
    assert core.episode_data.tolerance == 2 and core.image_size == (10, 12) and core.ranking_k == 5
    assert core.episode_data.frame_aligned and core.dataset_info["tolerance"] == 2
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (10, 12, 3) and info["database"][0].shape == (10, 12, 3)


def test_env_kwargs_list_matches_the_constructor():
    params = inspect.signature(PlaceRecognitionEnv.__init__).parameters
    assert {n for n, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY} == ENV_KWARGS


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_sync_and_async_on_the_synthetic_route(mode):
    venv = gymnasium.make_vec("placebench/Synthetic-v0", num_envs=2, vectorization_mode=mode, num_frames=10,
                              image_size=(16, 24), protocol="random-starts", episode_length=3)
    try:
        obs, infos = venv.reset(seed=0)
        assert obs["image"].shape == (2, 16, 24, 3) and len(infos["database"][1]) == 10
        actions = {"match": np.array([0, -1]), "confidence": np.zeros(2),
                   "ranking": np.full((2, venv.get_attr("ranking_k")[0]), -1), "scenes": np.full((2, 5), -1),
                   "candidate": np.full(2, -1)}
        for _ in range(3):
            obs, _, terminated, _, infos = venv.step(actions)
        assert terminated.all() and infos["outcome"][1] in ("FN", "TN")
        obs, rewards, terminated, _, _ = venv.step(actions)  # the autoreset step: action ignored, reward 0
        assert not terminated.any() and rewards.tolist() == [0.0, 0.0]
    finally:
        venv.close()


def test_evaluate_on_the_synthetic_route_by_id():
    from baselines.sanity import OracleLocalizer, PixelNNLocalizer

    kwargs = {"num_frames": 20, "image_size": (24, 32)}
    oracle = placebench.evaluate(OracleLocalizer(env="placebench/Synthetic-v0", env_kwargs=kwargs),
                                 "placebench/Synthetic-v0", progress=False, **kwargs)
    assert oracle.summary["precision"] == 1.0 and oracle.summary["recall"] == 1.0 and oracle.summary["auprc"] == 1.0
    assert oracle.metadata["env"] == {"id": "placebench/Synthetic-v0",
                                      "kwargs": {"num_frames": 20, "image_size": [24, 32], "protocol": "full"}}
    pix = placebench.evaluate(PixelNNLocalizer(size=(12, 16), patch=4), "placebench/Synthetic-v0",
                              progress=False, **kwargs)
    assert len(pix) == len(oracle)


def test_unknown_env_id_lists_the_known_ones():
    from placebench.evaluation import resolve_env_id

    with pytest.raises(UnknownNameError) as err:
        resolve_env_id("placebench/GardenPoint-v0")
    for known in env_ids():
        assert known in str(err.value)


def test_import_placebench_registers_ids_without_torch_or_pandas():
    code = ("import sys, placebench, gymnasium; "
            "assert 'placebench/Synthetic-v0' in gymnasium.registry; "
            "assert 'torch' not in sys.modules and 'pandas' not in sys.modules and 'baselines' not in sys.modules; "
            "env = gymnasium.make('placebench/Synthetic-v0', num_frames=6, image_size=(12, 16)); env.reset(seed=0); "
            "assert 'torch' not in sys.modules and 'baselines' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    # the module-prefixed form works without importing placebench first
    code = "import gymnasium; gymnasium.make('placebench:placebench/Synthetic-v0', num_frames=6, image_size=(12, 16))"
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
