r"""A warm start for a DesNet with factored layers, from a DesNet without them.

``python -m kornia_sobelnet.training.factor SOURCE OUT [--config lite]`` writes the weights file ``OUT`` of a DesNet of
``--config`` (default ``lite``) from ``SOURCE`` (a weights path or a packaged name such as ``desnet_fast``) whose
layers have the same channels, kernels and strides: layers of the same kind are copied, and each layer factored in the
target ``(c, k, s, 1)`` (a depthwise ``k x k`` convolution ``d`` then a 1x1 convolution ``p``) but plain in the source
gets the best rank-1 factorisation of the source kernel per input channel, ``W[:, i] ~= p[:, i] d[i]`` (from the SVD
of the ``c x k^2`` matrix ``W[:, i]``), and the source's bias. This is how the ``lite`` DesNet's training run started
(docs/training.md). ``--factor 4,6`` factors the ``layers`` entries 4 and 6 (counted from 1) of ``--config`` as
well: ``python -m kornia_sobelnet.training.factor desnet_lite OUT --factor 4,6`` starts a DesNet with two more factored
layers from the packaged ``lite`` one.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from torch import nn

from ..desnet import DesNet, is_factored
from ..weights import save_weights

__all__ = ["factored_start", "factored_layers", "rank1_factors", "main"]


def rank1_factors(weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The best rank-1 factorisation of a ``(C_out, C_in, k, k)`` kernel per input channel.

    Returns:
        ``(depthwise, pointwise, energy)``: ``(C_in, 1, k, k)`` and ``(C_out, C_in, 1, 1)`` weights whose product
        ``pointwise[:, i] * depthwise[i]`` is the rank-1 part of ``weight[:, i]``, and the share of each input
        channel's squared norm it keeps, ``(C_in,)``.
    """
    c_out, c_in, kh, kw = weight.shape
    mats = weight.detach().permute(1, 0, 2, 3).reshape(c_in, c_out, kh * kw)
    u, sv, vh = torch.linalg.svd(mats, full_matrices=False)
    root = sv[:, :1].sqrt()
    depthwise = (vh[:, 0] * root).reshape(c_in, 1, kh, kw)
    pointwise = (u[:, :, 0] * root).t().reshape(c_out, c_in, 1, 1)
    energy = sv[:, 0] ** 2 / (sv**2).sum(dim=1).clamp_min(1e-30)
    return depthwise, pointwise, energy


def _layers(net: DesNet) -> list[list[nn.Conv2d]]:
    """The convolutions of each ``layers`` entry of ``net`` (one, or two for a factored layer)."""
    convs = [m for m in net.net if isinstance(m, nn.Conv2d)]
    out, i = [], 0
    for layer in net.conf["layers"]:
        n = 2 if is_factored(layer) else 1
        out.append(convs[i : i + n])
        i += n
    return out


def factored_start(source: DesNet, target: DesNet) -> DesNet:
    """``target`` (modified in place and returned) started from ``source``: plain layers copied, factored layers
    from :func:`rank1_factors` of the source kernel. The two must agree on every layer's channels, kernel and
    stride, and ``target`` must be factored wherever ``source`` is (a factored layer is copied as it is)."""
    src_layers, dst_layers = _layers(source), _layers(target)
    if [tuple(layer[:3]) for layer in source.conf["layers"]] != [tuple(layer[:3]) for layer in target.conf["layers"]]:
        raise ValueError(f"the DesNets differ in channels, kernels or strides: {source.conf['layers']} vs "
                         f"{target.conf['layers']}")
    with torch.no_grad():
        for src, dst in zip(src_layers, dst_layers):
            if len(src) > len(dst):
                raise ValueError("the source DesNet has a factored layer where the target has a plain one: a factored "
                                 "layer cannot be unfactored")
            if len(src) == len(dst):  # the same kind of layer: copied
                for s, d in zip(src, dst):
                    d.weight.copy_(s.weight)
                    if s.bias is not None:
                        d.bias.copy_(s.bias)
                continue
            depthwise, pointwise, _ = rank1_factors(src[0].weight)
            dst[0].weight.copy_(depthwise)
            dst[1].weight.copy_(pointwise)
            dst[1].bias.copy_(src[0].bias)
    return target


def factored_layers(layers: tuple[tuple[int, ...], ...], factor: list[int]) -> tuple[tuple[int, ...], ...]:
    """``layers`` with the entries ``factor`` (counted from 1) made factored layers ``(c, k, s, 1)``; raises naming an
    entry that does not exist."""
    bad = [i for i in factor if not 1 <= i <= len(layers)]
    if bad:
        raise ValueError(f"--factor takes layer numbers 1..{len(layers)}, got {bad}")
    return tuple((*layer[:3], 1) if i + 1 in factor else tuple(layer) for i, layer in enumerate(layers))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m kornia_sobelnet.training.factor", description=__doc__.split("\n")[0])
    p.add_argument("source", help="DesNet weights: a path or a packaged name (desnet_fast)")
    p.add_argument("out", help="the weights file to write")
    p.add_argument("--config", default="lite", help="the named DesNet configuration to start (default: lite)")
    p.add_argument("--factor", default="", help="comma-separated layer numbers (from 1) of --config to factor as well, "
                                                "e.g. 4,6")
    args = p.parse_args(argv)
    try:
        factor = [int(v) for v in args.factor.split(",") if v.strip()]
    except ValueError:
        p.error(f"--factor takes comma-separated layer numbers, got {args.factor!r}")
    try:
        layers = factored_layers(DesNet(config=args.config).conf["layers"], factor)
    except ValueError as e:
        p.error(str(e))
    target = factored_start(DesNet.from_pretrained(args.source), DesNet(config=args.config, layers=layers))
    save_weights(Path(args.out), target.state_dict(), target.conf)
    extra = f", layers {','.join(map(str, factor))} factored as well" if factor else ""
    print(f"wrote {args.out}: DesNet {args.config}{extra} from {args.source}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
