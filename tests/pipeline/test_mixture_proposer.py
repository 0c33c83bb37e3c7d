"""A mixture of proposers: K split by weights, each part's own seed, the spec syntax and its
errors, and shipped generators mixed end to end."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import ConfigError, ModelError
from fpte.grasp import Grasps
from fpte.pipeline import GeneratorProposer, MixtureProposer, observe_scene
from fpte.pipeline.components import load_evaluator, make_proposer, mixture_parts
from fpte.pipeline.proposers import split_count
from fpte.robot import RobotModel
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


@given(
    st.integers(0, 2000),
    st.lists(st.floats(0.01, 100.0, allow_nan=False), min_size=1, max_size=6),
)
def test_split_count_sums_to_k_and_follows_the_weights(k: int, weights: list[float]) -> None:
    n = split_count(k, weights)
    assert sum(n) == k and all(x >= 0 for x in n) and len(n) == len(weights)
    exact = k * np.asarray(weights) / sum(weights)
    assert np.all(np.abs(np.asarray(n) - exact) < 1.0 + 1e-9)  # largest remainder: within one


@pytest.mark.parametrize("bad", [[], [1.0, 0.0], [1.0, -2.0], [float("nan")], [float("inf"), 1.0]])
def test_split_count_refuses_bad_weights(bad: list[float]) -> None:
    with pytest.raises(ConfigError, match="weights"):
        split_count(8, bad)


def test_mixture_spec_parts() -> None:
    assert mixture_parts("diffusion_d8") == [("diffusion_d8", 1.0)]
    assert mixture_parts("diffusion_d8+cvae") == [("diffusion_d8", 1.0), ("cvae", 1.0)]
    assert mixture_parts("diffusion_d8:3+cvae:1") == [("diffusion_d8", 3.0), ("cvae", 1.0)]
    assert mixture_parts("a/b.safetensors:2+cvae") == [("a/b.safetensors", 2.0), ("cvae", 1.0)]
    for bad in ("diffusion_d8+cvae:x", "diffusion_d8+cvae:0", "+cvae", "diffusion_d8+:2", "a+cvae:-1"):
        with pytest.raises(ConfigError, match="mixture"):
            mixture_parts(bad)


def test_a_file_whose_name_holds_a_plus_is_one_part(tmp_path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "gen+v2.safetensors"
    f.write_bytes(b"")
    assert mixture_parts(str(f)) == [(str(f), 1.0)]


def test_an_unknown_part_fails_up_front() -> None:
    with pytest.raises(ModelError, match="unknown generator 'nope'"):
        make_proposer("diffusion_d8+nope", RobotModel.lbr4_allegro())


@pytest.fixture(scope="module")
def observed() -> dict:
    robot = RobotModel.lbr4_allegro()
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("box_01"),), seed=0), robot=robot)
    basis = BasisPointSet.from_config(BpsConfig())
    obs = observe_scene(scene, scene.new_data(), basis, n_points=512, rng=np.random.default_rng(0))
    return {"robot": robot, "obs": obs}


def _same_rows(a: Grasps, b: Grasps) -> bool:
    return bool(
        np.allclose(a.Ts_object_hand, b.Ts_object_hand) and np.allclose(a.thetas_grasp, b.thetas_grasp)
    )


def test_mixture_of_shipped_generators_draws_each_share_from_its_part(observed: dict) -> None:
    """'cvae:3+mdn:1' at K = 16: the first 12 rows are the cvae's own 12 (its seed), the last 4
    the mdn's 4 (the second part's seed), and the same call gives the same grasps."""
    robot, obs = observed["robot"], observed["obs"]
    mix = make_proposer("cvae:3+mdn:1", robot)
    assert isinstance(mix, MixtureProposer) and mix.name == "cvae:3+mdn:1"
    got = mix.propose(obs, 16, seed=4)
    assert len(got) == 16
    cvae, mdn = (p for p, _ in mix.parts)
    assert isinstance(cvae, GeneratorProposer) and isinstance(mdn, GeneratorProposer)
    assert _same_rows(got[:12], cvae.propose(obs, 12, seed=4))
    assert _same_rows(got[12:], mdn.propose(obs, 4, seed=4 + 7919))
    assert _same_rows(got, mix.propose(obs, 16, seed=4))
    # two parts of one generator draw different samples (their seeds differ)
    twin = make_proposer("cvae+cvae", robot).propose(obs, 8, seed=0)
    assert not np.allclose(twin.Ts_object_hand[:4], twin.Ts_object_hand[4:])


def test_evaluator_guided_mixture_keeps_each_parts_best(observed: dict) -> None:
    """With oversample, each part keeps its own share's best: the mixture's first rows are the
    guided first part's, whatever the second part proposes."""
    robot, obs = observed["robot"], observed["obs"]
    ev = load_evaluator("evaluator")
    mix = make_proposer("cvae+mdn", robot, ev, oversample=2)
    assert isinstance(mix, MixtureProposer)
    got = mix.propose(obs, 10, seed=1)
    first, _ = mix.parts[0]
    assert _same_rows(got[:5], first.propose(obs, 5, seed=1))
    s = ev.score(obs.bps, got)
    assert np.all(np.diff(s[:5]) <= 1e-6) and np.all(np.diff(s[5:]) <= 1e-6)  # each share best first
