"""AeroCharge from Python: the exact UAV wireless-power-transfer MDP of
docs/model.md as a Gymnasium environment, at Rust speed.

- ``aerocharge.Env``: a ``gymnasium.Env`` over the Rust core's ``Env``
  (``gymnasium.make("AeroCharge-v0", ...)`` builds it too).
- ``aerocharge.VectorEnv``: ``num_envs`` of them stepped in one Rust call into
  preallocated arrays, with Gymnasium's next-step autoreset.
- ``aerocharge.Policy``: the ``no_std`` policy kernel on a float or int8 blob
  (``policies/default.bin``, or any blob ``aerocharge train`` exports).
- ``aerocharge.evaluate``: ``aerocharge evaluate --out`` from Python, on the
  same seeds with the same numbers.

A scenario is a TOML path, a dict of the keys ``aerocharge scenario`` prints,
or ``None`` for docs/model.md's defaults; keyword arguments override single
keys (``Env(motion="copter")``). Every bad input is a ``ValueError`` naming
the field or argument and what is allowed.
"""

from __future__ import annotations

import json
import math
import os
import re
from typing import Any, Callable, Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _core

__all__ = [
    "Env",
    "VectorEnv",
    "Policy",
    "Pilot",
    "evaluate",
    "baselines",
    "scenario_toml",
]

ScenarioLike = Union[None, str, "os.PathLike[str]", dict]


def _toml_value(key: str, v: Any) -> str:
    """One scenario value as TOML (JSON's spelling is TOML's for these)."""
    if isinstance(v, (bool, int, str)):
        return json.dumps(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"scenario field `{key}` = {v}: allowed a finite number")
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(key, x) for x in v) + "]"
    if isinstance(v, np.ndarray):
        return _toml_value(key, v.tolist())
    if isinstance(v, (np.integer, np.floating, np.bool_)):
        return _toml_value(key, v.item())
    raise ValueError(
        f"scenario field `{key}`: allowed a number, a string, a boolean or a list, "
        f"got {type(v).__name__}"
    )


def _dict_toml(d: dict) -> str:
    lines = []
    for k, v in d.items():
        if not isinstance(k, str):
            raise ValueError(f"scenario key {k!r}: allowed a string")
        lines.append(f"{json.dumps(k)} = {_toml_value(k, v)}")
    return "\n".join(lines) + "\n"


def scenario_toml(scenario: ScenarioLike = None, **overrides: Any) -> tuple[Optional[str], str]:
    """The scenario as TOML text and a name for its errors.

    ``scenario`` is a TOML path, a dict or ``None`` (the defaults);
    ``overrides`` replace single keys of it.
    """
    if scenario is None:
        base: dict = {}
        text: Optional[str] = None
        source = "<defaults>"
    elif isinstance(scenario, dict):
        base = dict(scenario)
        text = None
        source = "<dict>"
    elif isinstance(scenario, (str, os.PathLike)):
        path = os.fspath(scenario)
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except OSError as e:
            raise ValueError(f"{path}: cannot read the scenario: {e.strerror}") from None
        base = {}
        source = path
    else:
        raise ValueError(
            "scenario: allowed a TOML path, a dict of scenario keys or None, "
            f"got {type(scenario).__name__}"
        )
    base.update(overrides)
    if text is None:
        if base and source == "<defaults>":
            source = "<overrides>"
        return (_dict_toml(base) if base else None), source
    if overrides:
        return _core.merge_toml(text, _dict_toml(overrides), source), source + " + overrides"
    return text, source


def _named(make: Callable[[Optional[str], str], Any], scenario: ScenarioLike, overrides: dict) -> Any:
    """``make(toml, source)``, an error on a line of TOML written from a dict
    renamed to the dict's key (each key is a line of its own)."""
    toml, source = scenario_toml(scenario, **overrides)
    try:
        return make(toml, source)
    except ValueError as e:
        keys = None
        if toml is not None and source in ("<dict>", "<overrides>"):
            keys = [k for k in (dict(scenario) if isinstance(scenario, dict) else {})] + [
                k for k in overrides if not (isinstance(scenario, dict) and k in scenario)
            ]
        m = re.match(re.escape(source) + r":(\d+):\d+: (.*)$", str(e), re.S)
        if keys and m and 1 <= int(m.group(1)) <= len(keys):
            raise ValueError(f"{source}: scenario field `{keys[int(m.group(1)) - 1]}`: {m.group(2)}") from None
        raise


def _seed_of(seed: Any, what: str = "seed") -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"{what} = {seed!r}: allowed an integer in 0..2**64")
    s = int(seed)
    if not 0 <= s < 2**64:
        raise ValueError(f"{what} = {s}: allowed an integer in 0..2**64")
    return s


def _no_options(options: Optional[dict]) -> None:
    if options:
        raise ValueError(f"options: this environment takes none, got {sorted(options)}")


class Env(gym.Env):
    """The AeroCharge MDP (docs/model.md) as a Gymnasium 1.x environment.

    Observation: a ``Box`` of the scenario's observation mode (``paper``:
    ``2 + 2N`` values; ``extended`` and ``ego``: ``3 + 3N``), float32.
    Action: ``Box(-1, 1, (3,))``, the displacement and the transmit power
    (values outside are clamped, NaN is refused). Truncated after ``T``
    slots; never terminated.

    ``reset(seed=s)`` starts the episode of seed ``s`` (bit-identical to the
    Rust ``Env`` and to ``aerocharge trace --seed s``); later resets without a
    seed run ``s + 1, s + 2, ...``, as ``aerocharge evaluate`` does. With no
    seed ever given, the first comes from ``self.np_random``.

    ``info`` holds the slot's measures (``data_bits``, ``energy_j``, ``jain``,
    ...); at the episode's end ``info["episode"]`` holds the episode's under
    the names of ``aerocharge evaluate --out``; its upper bound on the
    collectable data (``data_bound_bits``, ``bound_fraction``) only with
    ``bound=True``: it costs a few milliseconds per episode, ten times the
    episode's 200 steps. ``slot_info=False`` leaves the slot's measures out
    (``info`` is empty but at the episode's end, where ``info["episode"]``
    is the same): half a step's cost from Python, for agents that read only the
    episode's measures.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: ScenarioLike = None,
        render_mode: Optional[str] = None,
        bound: bool = False,
        slot_info: bool = True,
        **overrides: Any,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}: allowed None (no rendering)")
        self._core = _named(
            lambda t, s: _core.Core(t, s, bool(bound), bool(slot_info)), scenario, overrides
        )
        lo, hi = self._core.observation_bounds()
        self.observation_space = spaces.Box(
            np.asarray(lo, np.float32), np.asarray(hi, np.float32), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self.render_mode = None
        self._next_seed: Optional[int] = None
        self.episode_seed: Optional[int] = None

    @property
    def scenario(self) -> str:
        """The effective scenario as TOML (``aerocharge scenario``'s print)."""
        return self._core.scenario_toml()

    @property
    def n_sensors(self) -> int:
        return self._core.n_sensors

    @property
    def slots(self) -> int:
        return self._core.slots

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        _no_options(options)
        if seed is not None:
            ep = _seed_of(seed)
            super().reset(seed=ep % 2**63)
        elif self._next_seed is not None:
            ep = self._next_seed
        else:
            super().reset()
            ep = int(self.np_random.integers(0, 2**63))
        self._next_seed = (ep + 1) % 2**64
        self.episode_seed = ep
        return self._core.reset(ep), {"seed": ep}

    def step(self, action):
        obs, reward, truncated, info = self._core.step(action)
        return obs, float(reward), False, truncated, info

    def metrics(self) -> dict:
        """The episode's measures so far."""
        return self._core.metrics()


class VectorEnv(gym.vector.VectorEnv):
    """``num_envs`` AeroCharge environments stepped in one Rust call.

    Observations, rewards and flags are written into arrays allocated once;
    ``copy=False`` returns those arrays themselves (valid until the next
    call). Autoreset is Gymnasium's next-step mode: the call after an env's
    last slot resets it (its action ignored, reward 0). ``reset(seed=s)``
    starts env ``i`` on the episode of seed ``s + i``; its later episodes run
    ``s + i + k num_envs``. ``threads > 1`` steps the envs on that many
    threads, the GIL released.

    ``infos`` is empty except where an episode ended: then
    ``infos["episode"]`` holds its measures (Gymnasium's per-key arrays with
    the ``"_episode"`` mask; the upper bound only with ``bound=True``, as for
    ``Env``).
    """

    metadata = {"render_modes": [], "autoreset_mode": None}

    def __init__(
        self,
        num_envs: int,
        scenario: ScenarioLike = None,
        threads: int = 1,
        copy: bool = True,
        bound: bool = False,
        **overrides: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or not 1 <= num_envs <= 65536:
            raise ValueError(f"num_envs = {num_envs!r}: allowed an integer in 1..=65536")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= 256:
            raise ValueError(f"threads = {threads!r}: allowed an integer in 1..=256")
        single = _named(_core.Core, scenario, overrides)
        toml, source = scenario_toml(scenario, **overrides)
        self._core = _core.VectorCore(int(num_envs), toml, source, int(threads), bool(bound))
        self._scenario_text = single.scenario_toml()
        lo, hi = single.observation_bounds()
        self.num_envs = int(num_envs)
        self.single_observation_space = spaces.Box(
            np.asarray(lo, np.float32), np.asarray(hi, np.float32), dtype=np.float32
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self.copy = copy
        n, d = self.num_envs, len(lo)
        self._obs = np.zeros((n, d), np.float32)
        self._rewards = np.zeros(n, np.float32)
        self._terminated = np.zeros(n, np.bool_)
        self._truncated = np.zeros(n, np.bool_)
        self._autoreset = np.zeros(n, np.bool_)
        self._seeded = False

    def reset(self, *, seed: Optional[Union[int, list]] = None, options: Optional[dict] = None):
        _no_options(options)
        if isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs or any(
                _seed_of(s, "seed[i]") != _seed_of(seed[0], "seed[0]") + i for i, s in enumerate(seed)
            ):
                raise ValueError("seed: allowed an integer, or the list [s, s + 1, ..., s + num_envs - 1]")
            seed = seed[0]
        if seed is None:
            super().reset()
            s = int(self.np_random.integers(0, 2**63))
        else:
            s = _seed_of(seed)
            super().reset(seed=s % 2**63)
        self._core.reset(s, self._obs)
        self._truncated[:] = False
        self._autoreset[:] = False
        obs = self._obs.copy() if self.copy else self._obs
        return obs, {}

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (self.num_envs, 3):
            raise ValueError(f"actions: expected shape ({self.num_envs}, 3), got {a.shape}")
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        ended = self._core.step(a, self._obs, self._rewards, self._truncated, self._autoreset)
        infos: dict = {}
        if ended:
            # what `_add_info` builds from each env's `metrics(i)`, in one call
            infos["episode"], infos["_episode"] = self._core.episode_infos(ended)
        if self.copy:
            return (
                self._obs.copy(),
                self._rewards.astype(np.float64),
                self._terminated.copy(),
                self._truncated.copy(),
                infos,
            )
        return self._obs, self._rewards, self._terminated, self._truncated, infos


try:  # Gymnasium >= 1.1 names the autoreset mode
    VectorEnv.metadata["autoreset_mode"] = gym.vector.AutoresetMode.NEXT_STEP
except AttributeError:  # pragma: no cover - Gymnasium 1.0
    VectorEnv.metadata.pop("autoreset_mode")


class Policy:
    """The ``no_std`` policy kernel on a weight blob.

    ``Policy.load(path, env=None)`` reads and checks the blob (magic, sizes,
    checksum; float or int8) and, given an env, that it reads the env's
    observation. ``act(obs)`` takes one observation ``(obs_dim,)`` or a batch
    ``(B, obs_dim)`` and returns ``(3,)`` or ``(B, 3)`` actions in ``[-1, 1]``.

    A residual blob (``rho`` is not None; the shipped ``policies/default.bin``
    is one) corrects the planner: it reads the env's observation followed by
    the planner's action ``b`` (``obs_dim`` = the env's + 3) and ``act``
    returns ``clip(b + rho u, -1, 1)``. ``evaluate`` flies it with the
    planner, as the CLI, the firmware loop and the MAVLink bridge do, and
    ``Pilot(policy, env)`` flies it step by step in an ``Env``. A residual
    with a learned dwell (``dwell`` is True) keeps the planner's power
    (``act`` returns ``b``'s third value) and sets the planner's dwell with
    its third output: only ``Pilot`` and ``evaluate`` fly that part.
    """

    def __init__(self, blob: bytes, name: str = "<blob>"):
        if not isinstance(blob, (bytes, bytearray, memoryview)):
            raise ValueError(f"blob: allowed bytes, got {type(blob).__name__}")
        self._blob = bytes(blob)
        self._core = _core.Policy(self._blob, name)
        self.name = name

    @classmethod
    def load(cls, path: Union[str, "os.PathLike[str]"], env: Any = None) -> "Policy":
        p = os.fspath(path)
        try:
            with open(p, "rb") as f:
                blob = f.read()
        except OSError as e:
            raise ValueError(f"{p}: cannot read the policy: {e.strerror}") from None
        policy = cls(blob, p)
        if env is not None:
            policy.check(env)
        return policy

    def check(self, env: Any) -> None:
        """Refuses an env (or scenario) whose observation this blob was not trained for."""
        if isinstance(env, gym.Env):
            env = env.unwrapped
        if isinstance(env, Env):
            self._core.check(env.scenario, "<env>")
        elif isinstance(env, VectorEnv):
            self._core.check(_core_scenario(env), "<env>")
        else:
            toml, source = scenario_toml(env)
            self._core.check(toml, source)

    @property
    def obs_dim(self) -> int:
        return self._core.obs_dim

    @property
    def observation_mode(self) -> str:
        return self._core.observation_mode

    @property
    def rho(self) -> Optional[float]:
        """A residual blob's correction scale, else None."""
        return self._core.rho

    @property
    def dwell(self) -> bool:
        """True for a residual whose third output sets the planner's dwell."""
        return self._core.dwell

    @property
    def quantized(self) -> bool:
        return self._core.quantized

    def act(self, obs) -> np.ndarray:
        o = np.ascontiguousarray(obs, dtype=np.float32)
        if o.ndim == 1:
            if o.shape[0] != self.obs_dim:
                raise ValueError(f"obs: expected shape ({self.obs_dim},), got {o.shape}")
            return self._core.act_one(o)
        if o.ndim == 2:
            if o.shape[1] != self.obs_dim:
                raise ValueError(f"obs: expected shape (B, {self.obs_dim}), got {o.shape}")
            return self._core.act_batch(o)
        raise ValueError(f"obs: expected shape ({self.obs_dim},) or (B, {self.obs_dim}), got {o.shape}")

    __call__ = act


class Pilot:
    """A ``Policy`` flown in one ``Env`` step by step, as ``evaluate``, the
    firmware loop and the MAVLink bridge fly it: for a residual blob the
    planner runs on the env's own state (once per slot) and the kernel
    corrects its action; a plain blob is the kernel on the observation.

    ``pilot.reset()`` after each ``env.reset(...)``, then ``pilot.act()``
    gives the action of the env's coming slot::

        env = aerocharge.Env("policies/default.toml")
        pilot = aerocharge.Pilot(aerocharge.Policy.load("policies/default.bin"), env)
        obs, info = env.reset(seed=0)
        pilot.reset()
        truncated = False
        while not truncated:
            obs, reward, terminated, truncated, info = env.step(pilot.act())

    A slot the kernel refuses flies the fallback (the planner's own action,
    or holding at the lowest power) and is counted in ``refused``.
    """

    def __init__(self, policy: "Policy", env: Any):
        if not isinstance(policy, Policy):
            raise ValueError(f"policy: allowed an aerocharge.Policy, got {type(policy).__name__}")
        e = env.unwrapped if isinstance(env, gym.Env) else env
        if not isinstance(e, Env):
            raise ValueError(f"env: allowed an aerocharge.Env, got {type(env).__name__}")
        self._env = e
        self._core = _core.Pilot(policy._blob, e._core, policy.name)
        self.policy = policy

    def reset(self) -> None:
        """Call after ``env.reset(...)``: a residual's planner plans its route."""
        self._core.reset(self._env._core)

    def act(self) -> np.ndarray:
        """The action ``(3,)`` for the env's coming slot."""
        return self._core.act(self._env._core)

    @property
    def refused(self) -> int:
        return self._core.refused

    @property
    def rho(self) -> Optional[float]:
        return self.policy.rho


def _core_scenario(venv: VectorEnv) -> str:
    return venv._scenario_text


def evaluate(
    policy: Union[str, Policy, Callable[[np.ndarray], Any]],
    episodes: int = 100,
    scenario: ScenarioLike = None,
    seed: int = 0,
    **overrides: Any,
) -> dict:
    """``aerocharge evaluate --out``'s JSON as a dict: ``policy`` (a baseline
    name, a ``Policy`` or a callable of the observation) on ``episodes``
    episodes of seeds ``seed, seed + 1, ...``, the same numbers as the CLI."""
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)):
        raise ValueError(f"episodes = {episodes!r}: allowed an integer in 1..=1000000")
    toml, source = scenario_toml(scenario, **overrides)
    if isinstance(policy, Policy):
        text = _core.evaluate(policy._core, int(episodes), toml, source, _seed_of(seed), policy.name)
    else:
        text = _core.evaluate(policy, int(episodes), toml, source, _seed_of(seed))
    return json.loads(text)


def baselines() -> list:
    """The baselines' names (``planner``, ``tour``, ...)."""
    return list(_core.baselines())


gym.register(id="AeroCharge-v0", entry_point="aerocharge:Env", vector_entry_point="aerocharge:VectorEnv")
