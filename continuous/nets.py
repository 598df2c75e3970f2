"""Batched MLP ensembles: ``n`` independent MLPs evaluated in one ``baddbmm`` per layer.

The twin critics of TD3 and of the meta-policy are an ensemble of 2; an actor is an
ensemble of 1. Parameters are initialised from an explicit ``torch.Generator`` (the
``nn.Linear`` default, ``U(−1/√fan_in, 1/√fan_in)``), so a seed fixes every weight.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn


class EnsembleMLP(nn.Module):
    """``n`` MLPs ``in_dim → hidden… → out_dim`` with ReLU between layers.

    ``forward(x)`` takes ``x`` of shape ``(B, in_dim)`` (shared by all members) or
    ``(n, B, in_dim)`` and returns ``(n, B, out_dim)``.
    """

    def __init__(self, n: int, in_dim: int, hidden: tuple[int, ...], out_dim: int,
                 generator: torch.Generator, device: torch.device | str = "cpu",
                 activation: str = "relu"):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.activation = activation
        self.act = ACTIVATIONS[activation]
        dims = [in_dim, *hidden, out_dim]
        self.n = n
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fin, fout in itertools.pairwise(dims):
            bound = 1.0 / math.sqrt(fin)
            w = torch.empty(n, fin, fout)
            b = torch.empty(n, 1, fout)
            nn.init.uniform_(w, -bound, bound, generator=generator)
            nn.init.uniform_(b, -bound, bound, generator=generator)
            self.weights.append(nn.Parameter(w.to(device)))
            self.biases.append(nn.Parameter(b.to(device)))
        # plain-list view of the same Parameter objects (load_state_dict copies in place);
        # avoids ParameterList indexing overhead on every forward
        self._layers = list(zip(self.weights, self.biases))

    def forward_split(self, shared: torch.Tensor, pair: torch.Tensor,
                      member: int | slice | None = None,
                      detach_params: bool = False) -> torch.Tensor:
        """``forward(cat([repeat(shared, m), pair], -1))`` without repeating ``shared``.

        ``shared`` is ``(B, s)`` (e.g. the states), ``pair`` is ``(B·m, p)`` (e.g. ``z`` and
        ``a`` of ``m`` relabelled pairs per state, transition-major). The first layer's
        ``shared`` block is multiplied once per state, not once per pair: with obs 70 and
        ``m = 4`` that removes ~70 % of the first layer's work. Equal to :meth:`forward` on
        the concatenation up to float rounding. ``shared`` may also be ``(n, B, s)`` and
        ``pair`` ``(n, B·m, p)``: one block per member (an ensemble over runs).
        """
        (w, b), rest = self._layers[0], self._layers[1:]
        w, b = _pick(w, b, member, detach_params)
        n, s = w.shape[0], shared.shape[-1]
        B, N = shared.shape[-2], pair.shape[-2]
        m = N // B
        hs = torch.matmul(shared, w[:, :s])  # (n, B, h)
        if pair.dim() == 2:
            pair = pair.unsqueeze(0).expand(n, -1, -1)
        hp = torch.baddbmm(b, pair, w[:, s:])  # (n, N, h)
        x = (hp.view(n, B, m, -1) + hs.unsqueeze(2)).view(n, N, -1)
        if not rest:
            return x.float()
        return self._tail(self.act(x), rest, member, detach_params)

    def _tail(self, x, layers, member, detach_params):
        last = len(layers) - 1
        for i, (w, b) in enumerate(layers):
            w, b = _pick(w, b, member, detach_params)
            x = _layer(x, w, b, final=i == last, act=self.act)
        return x

    def forward(self, x: torch.Tensor, member: int | slice | None = None,
                detach_params: bool = False) -> torch.Tensor:
        """Evaluate all members (or only ``member``, keeping a leading axis of 1).

        ``detach_params`` uses detached weights: gradients flow to ``x`` only (the TD3
        actor loss needs ∂ψ/∂a but no critic weight gradients).
        """
        last = len(self._layers) - 1
        for i, (w, b) in enumerate(self._layers):
            w, b = _pick(w, b, member, detach_params)
            if x.dim() == 2:
                x = x.unsqueeze(0).expand(w.shape[0], -1, -1)
            x = _layer(x, w, b, final=i == last, act=self.act)
        return x


def _pick(w: torch.Tensor, b: torch.Tensor, member: int | slice | None,
          detach_params: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """The weights of the members ``member`` selects: all (``None``), one (an int; the
    leading axis is kept) or a slice (e.g. ``slice(0, None, 2)``: the first critic of
    each twin pair in an ensemble over runs)."""
    if isinstance(member, int):
        w, b = w[member : member + 1], b[member : member + 1]
    elif member is not None:
        w, b = w[member], b[member]
    if detach_params:
        w, b = w.detach(), b.detach()
    return w, b


#: Hidden-layer nonlinearities (``relu`` is TD3's; ``silu`` gives a smooth critic, whose
#: action gradient — what the actor climbs — is continuous).
ACTIVATIONS = {"relu": torch.relu, "silu": torch.nn.functional.silu, "elu": torch.nn.functional.elu}


def _layer(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor, final: bool,
           act=torch.relu) -> torch.Tensor:
    """One layer; under autocast the output layer still runs in fp32 (a bf16 output would
    quantise values of a few hundred to steps of 2)."""
    if not final:
        return act(torch.baddbmm(b, x, w))
    if not torch.is_autocast_enabled(x.device.type):
        return torch.baddbmm(b, x, w)
    with torch.autocast(device_type=x.device.type, enabled=False):
        return torch.baddbmm(b, x.float(), w)


def polyak(target: nn.Module, online: nn.Module, tau: float) -> None:
    """``target ← (1 − τ)·target + τ·online``, in place, one fused foreach call."""
    with torch.no_grad():
        tp = list(target.parameters())
        op = list(online.parameters())
        torch._foreach_lerp_(tp, op, tau)


def make_adam(params, lr: float) -> torch.optim.Optimizer:
    """Adam with the foreach implementation (deterministic on CPU)."""
    return torch.optim.Adam(params, lr=lr, foreach=True)


class ModuleState:
    """Mixin for the learner states: ``state_dict``/``load_state_dict`` over the modules
    and optimisers named in ``PARTS`` plus the integer ``n_updates`` (checkpoints)."""

    PARTS: tuple[str, ...] = ()

    def state_dict(self) -> dict:
        out = {name: getattr(self, name).state_dict() for name in self.PARTS}
        out["n_updates"] = torch.tensor(self.n_updates)
        return out

    def load_state_dict(self, state: dict) -> None:
        for name in self.PARTS:
            getattr(self, name).load_state_dict(state[name])
        self.n_updates = int(state["n_updates"])
