r"""Fuzzy controllers as TorchRL actors: ``TensorDictModule`` policies and a ``ProbabilisticActor``.

Any fuzzyrl controller -- a :class:`~fuzzyrl.fuzzy.controller.FuzzyController`, a
:class:`~fuzzyrl.fuzzy.hierarchy.HierarchicalController` such as
:func:`~fuzzyrl.algorithms.online_fcs.hflc.p1_hflc`, or any module mapping ``[..., I] -> [..., O]``
-- reads a vector of crisp inputs. An env gives a TensorDict of observation keys. The glue is
:class:`ObservationInputs`: a mapping from observation keys to indices (``{"sonar": [0, 1, 2],
"beacon": [0]}``), concatenated in the order given, which must be the order of the controller's
input variables, then an affine scaling ``x * scale + shift`` per input (units, sign conventions:
P1's bearing is positive to the right, the env's beacon bearing is counter-clockwise positive, so
P1 uses ``scale=-1`` on it).

* :func:`fuzzy_actor`: the deterministic policy, a ``TensorDictModule`` writing ``"action"``;
  ``env.rollout(T, fuzzy_actor(...))`` and TorchRL collectors take it as it is.
* :func:`fuzzy_probabilistic_actor`: the recipe for policy-gradient training (PPO): a
  ``ProbabilisticActor`` whose distribution is centred on the controller's output with a learnable
  log-std per output. Head ``"tanh_normal"`` (default) squashes into the action spec's bounds
  (``TanhNormal``; the controller's output is mapped through ``atanh`` to the pre-squash location,
  so the deterministic action *is* the controller's output); ``"normal"`` is an
  ``IndependentNormal`` around it (samples are projected into the spec by ``safe=True``).
  Gradients of the PPO loss reach the controller's learnable parameters (membership functions
  with ``learn_mf=True``, consequents with ``learn_consequents=True``).

A population controller (``batch_shape=(P,)``) drives ``N = P * B`` robots: robot ``n`` is
member ``n // B``. That reshape only holds for a batch of whole robots in order (rollouts,
collectors), not for shuffled minibatches, so gradient training uses unbatched controllers.

P4's Tbf ensemble (:class:`~fuzzyrl.algorithms.tbf_ensemble.ensemble.TbfEnsemble`) is not wrapped
here: it is a stateful on-line learner (ART categories grow, a keyed random stream breaks vote
ties, backing up after a mistake is part of its behaviour) whose vote is a discrete, piecewise
constant choice with no gradient, so neither the deterministic wrapper's contract (a pure map from
observation to action) nor a probabilistic head centred on it fits; its trainer drives it.

TorchRL and TensorDict are imported here, never by ``import fuzzyrl``.

>>> import torch
>>> from tensordict import TensorDict
>>> from fuzzyrl.algorithms.online_fcs import p1_hflc
>>> policy = fuzzy_actor(p1_hflc(), {"sonar": list(range(7)), "beacon": [0]},
...                      scale=[1.0] * 7 + [-1.0])
>>> td = TensorDict({"sonar": torch.full((4, 7), 2.0), "beacon": torch.zeros(4, 3)}, batch_size=[4])
>>> policy(td)["action"]          # open space, goal ahead: both wheels at VH (0.27 m/s)
tensor([[0.2700, 0.2700],
        [0.2700, 0.2700],
        [0.2700, 0.2700],
        [0.2700, 0.2700]])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor, nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, TanhNormal

__all__ = [
    "ObservationInputs",
    "ControllerPolicy",
    "GaussianHead",
    "fuzzy_actor",
    "fuzzy_probabilistic_actor",
    "controller_width",
]


def controller_width(controller: nn.Module) -> int | None:
    """Inputs ``I`` a controller reads: ``num_inputs`` of a flat controller; for a hierarchy the
    highest sensor index any behaviour or context feature reads, plus one; None if unknown."""
    n = getattr(controller, "num_inputs", None)
    if isinstance(n, int):
        return n
    if hasattr(controller, "behaviour_names") and hasattr(controller, "context_groups"):
        top = int(controller.context_groups.max()) if controller.context_groups.numel() else -1
        for name in controller.behaviour_names:
            idx = controller.behaviour_inputs(name)
            if idx.numel():
                top = max(top, int(idx.max()))
        return top + 1
    return None


class ObservationInputs(nn.Module):
    """Observation tensors -> the controller's input vector ``[..., I]``.

    Args:
        layout: observation key -> indices of its last dimension (None: all of them), in the
            order of the controller's input variables (``{"sonar": [0, 1, 2], "beacon": [0]}``).
        sizes: key -> width of that observation (needed where ``layout`` gives None).
        scale, shift: ``[I]`` (or scalars): ``x * scale + shift``, applied after gathering.

    ``forward(*obs)``: one tensor ``[..., D_k]`` per key, in ``layout`` order; returns
    ``[..., I]`` in the dtype of the first observation that is floating point (bool and
    integer observations are cast to it).
    """

    def __init__(
        self,
        layout: Mapping[str, Sequence[int] | None],
        *,
        sizes: Mapping[str, int] | None = None,
        scale: float | Sequence[float] | Tensor | None = None,
        shift: float | Sequence[float] | Tensor | None = None,
    ):
        super().__init__()
        if not layout:
            raise ValueError("layout: map at least one observation key to its indices")
        self.keys = list(layout)
        self._index_names = []
        width = 0
        for k, key in enumerate(self.keys):
            idx = layout[key]
            if idx is None:
                if sizes is None or key not in sizes:
                    raise ValueError(f"layout[{key!r}] is None (all of it): give sizes[{key!r}]")
                idx = range(int(sizes[key]))
            idx = torch.as_tensor(list(idx), dtype=torch.long)
            if idx.dim() != 1 or idx.numel() == 0 or bool((idx < 0).any()):
                raise ValueError(f"layout[{key!r}]: expected a non-empty list of indices >= 0, got {layout[key]}")
            self.register_buffer(f"_index{k}", idx)
            self._index_names.append(f"_index{k}")
            width += idx.numel()
        self.width = width
        self.register_buffer("scale", self._per_input("scale", scale, 1.0))
        self.register_buffer("shift", self._per_input("shift", shift, 0.0))

    def _per_input(self, name: str, value, default: float) -> Tensor:
        v = torch.as_tensor(default if value is None else value, dtype=torch.float32)
        if v.dim() == 0:
            v = v.expand(self.width)
        if v.shape != (self.width,):
            raise ValueError(f"{name}: expected a scalar or {self.width} values (one per input), got shape {tuple(v.shape)}")
        return v.clone()

    def index(self, k: int) -> Tensor:
        return getattr(self, self._index_names[k])

    def forward(self, *obs: Tensor) -> Tensor:
        if len(obs) != len(self.keys):
            raise ValueError(f"expected {len(self.keys)} observations ({self.keys}), got {len(obs)}")
        dtype = next((o.dtype for o in obs if o.is_floating_point()), self.scale.dtype)
        parts = [o.to(dtype).index_select(-1, self.index(k)) for k, o in enumerate(obs)]
        x = torch.cat(parts, dim=-1)
        return x * self.scale.to(dtype) + self.shift.to(dtype)


class ControllerPolicy(nn.Module):
    """Observations -> :class:`ObservationInputs` -> controller -> ``out * out_scale + out_shift``.

    ``forward(*obs)`` with observations ``[*N, D_k]`` returns ``[*N, O]``. A population controller
    (``batch_shape=(P,)``) gets the flattened robots viewed as ``[P, N / P, I]`` (robot ``n`` is
    member ``n // (N / P)``).
    """

    def __init__(self, controller: nn.Module, inputs: ObservationInputs, *,
                 out_scale: float | Sequence[float] | None = None,
                 out_shift: float | Sequence[float] | None = None):
        super().__init__()
        width = controller_width(controller)
        if width is not None and width != inputs.width:
            names = getattr(controller, "inputs", None)
            named = f" ({', '.join(v.name for v in names)})" if names else ""
            raise ValueError(f"the controller reads {width} inputs{named}, the layout gives {inputs.width}")
        self.inputs = inputs
        self.controller = controller
        self.population = tuple(getattr(controller, "batch_shape", ()))
        self.register_buffer("out_scale", torch.as_tensor(1.0 if out_scale is None else out_scale, dtype=torch.float32))
        self.register_buffer("out_shift", torch.as_tensor(0.0 if out_shift is None else out_shift, dtype=torch.float32))

    def forward(self, *obs: Tensor) -> Tensor:
        x = self.inputs(*obs)  # [*N, I]
        if self.population:
            lead = x.shape[:-1]
            y = self.controller(x.reshape(*self.population, -1, x.shape[-1]))
            y = y.reshape(*lead, y.shape[-1])
        else:
            y = self.controller(x)
        return y * self.out_scale.to(y.dtype) + self.out_shift.to(y.dtype)


def fuzzy_actor(
    controller: nn.Module,
    inputs: Mapping[str, Sequence[int] | None],
    *,
    scale=None,
    shift=None,
    sizes: Mapping[str, int] | None = None,
    out_key="action",
    out_scale=None,
    out_shift=None,
) -> TensorDictModule:
    """A deterministic TensorDict policy over ``controller``.

    Args:
        controller: maps ``[..., I] -> [..., O]`` (flat or hierarchical fuzzy controller, or any module).
        inputs: observation key -> indices, in the controller's input order (see :class:`ObservationInputs`).
        scale, shift: per-input affine scaling (``[I]`` or scalars).
        sizes: widths of keys whose indices are None (all).
        out_key: the key written (``"action"``); out_scale, out_shift: ``[O]`` output scaling.

    Returns:
        ``TensorDictModule(in_keys=list(inputs), out_keys=[out_key])``.
    """
    net = ControllerPolicy(controller, ObservationInputs(inputs, sizes=sizes, scale=scale, shift=shift),
                           out_scale=out_scale, out_shift=out_shift)
    return TensorDictModule(net, in_keys=list(inputs), out_keys=[out_key])


class GaussianHead(nn.Module):
    """``mean(*obs) -> (loc, scale)`` with a learnable ``log_std [O]`` shared over the batch.

    Args:
        mean: a module whose output ``[..., O]`` is the action's centre (a :class:`ControllerPolicy`).
        num_outputs: ``O``.
        init_std: initial standard deviation (action units for ``"normal"``, pre-squash units
            for ``"tanh_normal"``).
        bounds: ``(low [O], high [O])`` for the tanh head: ``loc = atanh(2 (mean - low) /
            (high - low) - 1)`` (clamped 1e-3 inside the bounds), so ``TanhNormal``'s
            deterministic sample equals ``mean``. None for the Normal head (``loc = mean``).
    """

    def __init__(self, mean: nn.Module, num_outputs: int, *, init_std: float = 0.3,
                 bounds: tuple[Tensor, Tensor] | None = None, min_std: float = 1e-4):
        super().__init__()
        if not init_std > 0:
            raise ValueError(f"init_std: expected > 0, got {init_std}")
        self.mean = mean
        self.log_std = nn.Parameter(torch.full((num_outputs,), float(torch.log(torch.tensor(init_std)))))
        self.min_std = float(min_std)
        self.tanh = bounds is not None
        if bounds is not None:
            low, high = (torch.as_tensor(b, dtype=torch.float32).expand(num_outputs).clone() for b in bounds)
            self.register_buffer("low", low)
            self.register_buffer("high", high)

    def forward(self, *obs: Tensor) -> tuple[Tensor, Tensor]:
        m = self.mean(*obs)
        if self.tanh:
            u = 2 * (m - self.low) / (self.high - self.low) - 1
            m = torch.atanh(u.clamp(-1 + 1e-3, 1 - 1e-3))
        scale = self.log_std.exp().clamp_min(self.min_std).expand_as(m)
        return m, scale


def fuzzy_probabilistic_actor(
    controller: nn.Module,
    inputs: Mapping[str, Sequence[int] | None],
    action_spec,
    *,
    head: str = "tanh_normal",
    init_std: float = 0.3,
    scale=None,
    shift=None,
    sizes: Mapping[str, int] | None = None,
    action_key="action",
) -> ProbabilisticActor:
    """The PPO recipe: a ``ProbabilisticActor`` centred on a fuzzy controller.

    Args:
        controller: an unbatched controller ``[..., I] -> [..., O]`` with learnable parameters.
        inputs, scale, shift, sizes: as in :func:`fuzzy_actor`.
        action_spec: the env's bounded continuous action spec (``env.action_spec``).
        head: ``"tanh_normal"`` (``TanhNormal`` inside the spec's bounds) or ``"normal"``
            (``IndependentNormal``; samples projected into the spec).
        init_std: initial std (see :class:`GaussianHead`).

    Writes ``loc``, ``scale``, ``action_key`` and ``action_log_prob`` (``return_log_prob=True``),
    which is what ``ClipPPOLoss`` reads. Actions are sampled under
    ``set_exploration_type(ExplorationType.RANDOM)`` (TorchRL collectors set it; wrap a plain
    ``env.rollout`` in it); otherwise (TorchRL's default for this actor, and under
    ``DETERMINISTIC``) the action is the controller's output (clipped 0.1 % inside the bounds
    for the tanh head).

    >>> import torch
    >>> from torchrl.data import Bounded
    >>> from fuzzyrl.algorithms.online_fcs import p1_hflc
    >>> spec = Bounded(-0.3, 0.3, shape=(4, 2))
    >>> actor = fuzzy_probabilistic_actor(p1_hflc(learn_consequents=True), {"sonar": None, "beacon": [0]},
    ...                                   spec, sizes={"sonar": 7}, scale=[1.0] * 7 + [-1.0])
    >>> from tensordict import TensorDict
    >>> td = actor(TensorDict({"sonar": torch.full((4, 7), 2.0), "beacon": torch.zeros(4, 3)}, batch_size=[4]))
    >>> td["action"].shape, td["action_log_prob"].shape
    (torch.Size([4, 2]), torch.Size([4]))
    """
    if head not in ("tanh_normal", "normal"):
        raise ValueError(f"head: {head!r} is not one of 'tanh_normal', 'normal'")
    if tuple(getattr(controller, "batch_shape", ())):
        raise ValueError("a probabilistic actor needs an unbatched controller (batch_shape=()): "
                         "minibatches are shuffled, so robots cannot be mapped to population members")
    mean = ControllerPolicy(controller, ObservationInputs(inputs, sizes=sizes, scale=scale, shift=shift))
    O = int(action_spec.shape[-1])
    if len(action_spec.shape) > 1:  # the env's [N, O] spec: minibatches have other batch sizes
        action_spec = action_spec[(0,) * (len(action_spec.shape) - 1)]
    if head == "tanh_normal":
        low, high = action_spec.space.low, action_spec.space.high
        low, high = low.reshape(-1, O)[0], high.reshape(-1, O)[0]
        module = GaussianHead(mean, O, init_std=init_std, bounds=(low, high))
        dist, kwargs = TanhNormal, {"low": low, "high": high, "tanh_loc": False}
    else:
        module = GaussianHead(mean, O, init_std=init_std)
        dist, kwargs = IndependentNormal, {}
    td_module = TensorDictModule(module, in_keys=list(inputs), out_keys=["loc", "scale"])
    return ProbabilisticActor(
        td_module, in_keys=["loc", "scale"], out_keys=[action_key], spec=action_spec,
        distribution_class=dist, distribution_kwargs=kwargs, return_log_prob=True,
        safe=head == "normal",
    )
