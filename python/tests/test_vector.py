"""aerocharge.VectorEnv against Gymnasium's own SyncVectorEnv of single
envs: the same observations, rewards, flags and autoresets, step for step."""

import gymnasium as gym
import numpy as np
import pytest

import aerocharge


def test_matches_gymnasiums_sync_vector_env_through_the_first_autoreset():
    # Gymnasium's own vector env over single aerocharge.Envs: the same
    # observations, rewards and flags for a whole episode, and the same
    # next-step autoreset (reward 0, no flag, the action ignored). After it
    # the two differ by design only in which episode seed each env runs next
    # (SyncVectorEnv: s + i + 1; VectorEnv: s + i + num_envs, disjoint).
    k, slots = 3, 6
    ours = aerocharge.VectorEnv(k, slots=slots)
    ref = gym.vector.SyncVectorEnv([lambda: aerocharge.Env(slots=slots) for _ in range(k)])
    assert ref.metadata["autoreset_mode"] == ours.metadata["autoreset_mode"]
    o1, _ = ours.reset(seed=40)
    o2, _ = ref.reset(seed=40)
    assert np.array_equal(o1, o2)
    rng = np.random.default_rng(5)
    for t in range(slots + 1):
        a = rng.uniform(-1, 1, (k, 3)).astype(np.float32)
        r1 = ours.step(a)
        r2 = ref.step(a)
        if t < slots:
            assert np.array_equal(r1[0], r2[0]), t
        assert np.array_equal(r1[1].astype(np.float32), r2[1].astype(np.float32)), t
        assert np.array_equal(r1[2], r2[2]) and np.array_equal(r1[3], r2[3]), t
        if t == slots - 1:
            assert r1[3].all() and r1[4]["_episode"].all()
            assert np.array_equal(r1[4]["episode"]["f1"], r2[4]["episode"]["f1"])
    # the autoreset step: reward 0, no flags, on both
    assert not r1[3].any() and not r1[1].any()


def test_spaces_and_metadata():
    v = aerocharge.VectorEnv(4, observation="ego")
    assert v.num_envs == 4
    assert v.single_observation_space.shape == (63,)
    assert v.observation_space.shape == (4, 63)
    assert v.action_space.shape == (4, 3)
    assert v.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, infos = v.reset(seed=0)
    assert obs.shape == (4, 63) and obs.dtype == np.float32 and infos == {}
    assert v.observation_space.contains(obs)


@pytest.mark.parametrize("threads", [1, 3])
def test_steps_like_gymnasiums_sync_vector_env_across_autoresets(threads):
    k, slots = 5, 7
    v = aerocharge.VectorEnv(k, threads=threads, slots=slots, observation="extended")
    ref = [aerocharge.Env(slots=slots, observation="extended") for _ in range(k)]
    obs, _ = v.reset(seed=100)
    episode = [0] * k
    for i, e in enumerate(ref):
        o, _ = e.reset(seed=100 + i)
        assert np.array_equal(obs[i], o)
    rng = np.random.default_rng(0)
    pending = [False] * k
    for step in range(3 * slots + 2):
        a = rng.uniform(-1, 1, (k, 3)).astype(np.float32)
        obs, rew, term, trunc, infos = v.step(a)
        assert not term.any()
        for i, e in enumerate(ref):
            if pending[i]:
                # next-step autoreset: this call reset env i, action ignored
                episode[i] += 1
                o, _ = e.reset(seed=100 + i + episode[i] * k)
                assert np.array_equal(obs[i], o) and rew[i] == 0 and not trunc[i]
                pending[i] = False
                continue
            o, r, _, tr, info = e.step(a[i])
            assert np.array_equal(obs[i], o), (step, i)
            assert rew[i] == np.float32(r) and trunc[i] == tr
            if tr:
                pending[i] = True
                assert infos["_episode"][i]
                assert infos["episode"]["f1"][i] == info["episode"]["f1"]
    assert sum(episode) == 2 * k


def test_threads_give_the_same_bits():
    a = aerocharge.VectorEnv(64, threads=1, copy=False)
    b = aerocharge.VectorEnv(64, threads=4, copy=False)
    oa, _ = a.reset(seed=9)
    ob, _ = b.reset(seed=9)
    rng = np.random.default_rng(1)
    for _ in range(250):
        u = rng.uniform(-1, 1, (64, 3)).astype(np.float32)
        ra = a.step(u)
        rb = b.step(u)
        assert np.array_equal(ra[0], rb[0]) and np.array_equal(ra[1], rb[1])
        assert np.array_equal(ra[3], rb[3])


def test_make_vec_uses_the_vector_entry_point():
    v = gym.make_vec("AeroCharge-v0", num_envs=3, vectorization_mode="vector_entry_point")
    obs, _ = v.reset(seed=0)
    assert obs.shape == (3, 42)


def test_bad_input_is_refused_with_nothing_stepped():
    v = aerocharge.VectorEnv(2)
    obs0, _ = v.reset(seed=0)
    bad = np.zeros((2, 3), np.float32)
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 2\] = NaN"):
        v.step(bad)
    with pytest.raises(ValueError, match=r"expected shape \(2, 3\), got \(3, 3\)"):
        v.step(np.zeros((3, 3)))
    # nothing moved: the next good step is the first
    obs, *_ = v.step(np.zeros((2, 3), np.float32))
    e = aerocharge.Env()
    e.reset(seed=0)
    o, *_ = e.step(np.zeros(3, np.float32))
    assert np.array_equal(obs[0], o)
    for bad_n in (0, -1, 1.5, 70000):
        with pytest.raises(ValueError, match="num_envs"):
            aerocharge.VectorEnv(bad_n)
    with pytest.raises(ValueError, match="threads"):
        aerocharge.VectorEnv(2, threads=0)
    with pytest.raises(ValueError, match="seed"):
        v.reset(seed=[0, 5])
    v.reset(seed=[4, 5])


def _same_infos(got, want):
    assert list(got) == list(want)
    for key, arr in want.items():
        if isinstance(arr, dict):
            _same_infos(got[key], arr)
            continue
        assert got[key].dtype == arr.dtype, key
        np.testing.assert_array_equal(got[key], arr, err_msg=key)


@pytest.mark.parametrize("bound", [False, True])
def test_episode_infos_are_what_gymnasiums_add_info_builds(bound):
    # the episode's measures come from Rust in one call: the same keys,
    # dtypes, values and masks as Gymnasium's `_add_info` over each env's
    # metrics, for all envs and for a subset
    k, slots = 3, 4
    v = aerocharge.VectorEnv(k, slots=slots, bound=bound)
    v.reset(seed=7)
    rng = np.random.default_rng(3)
    for _ in range(slots):
        _, _, _, trunc, infos = v.step(rng.uniform(-1, 1, (k, 3)).astype(np.float32))
    assert trunc.all()
    assert ("data_bound_bits" in infos["episode"]) == bound
    want = {}
    for i in range(k):
        want = v._add_info(want, {"episode": v._core.metrics(i)}, i)
    _same_infos(infos, want)
    ep, mask = v._core.episode_infos([2, 0])
    part = {}
    for i in (0, 2):
        part = v._add_info(part, {"episode": v._core.metrics(i)}, i)
    _same_infos({"episode": ep, "_episode": mask}, part)
    assert list(mask) == [True, False, True]
    with pytest.raises(ValueError, match="env 3: allowed 0..3"):
        v._core.episode_infos([3])
