"""Linear maps with their weight stored in fp32, fp16 or int8, for batch-1 sampling loops.

At batch 1 a denoising step reads every weight of the network from memory once (the GEMMs
have one row per time step), so the bytes of the weights, not the FLOPs, set the time
(benchmarks/RESULTS.md, "Batch-1 inference latency"). Fewer bytes per weight is the lever:

* ``"fp32"``: ``addmm`` with the stored weight (no copy), the exact path;
* ``"fp16"``: weight-only half precision: fbgemm keeps the weight packed in fp16 and computes
  in fp32 (activations stay fp32), half the bytes. Called through torch's
  ``fbgemm_linear_fp16_weight_fp32_activation`` (the packed matrix held by a tensor), the same
  kernel and numbers as ``quantized::linear_dynamic_fp16`` for 25 µs less per call
  (bench_planning: ~0.7 ms of a paper-size Actor step);
* ``"int8"``: fbgemm's dynamic int8 ``linear_dynamic``: the weight is int8 with one
  symmetric scale per output row (``max |w_row| / 127``), the activation is quantised to 8 bits
  per call (one affine scale per call, 7-bit range as fbgemm wants on x86), int32 accumulation;
  a quarter of the bytes.

Why not torch's weight-only int8 kernel (``aten._weight_int8pack_mm``, gpt-fast's) or bf16:
on this AVX2 CPU (no AVX-512) both are slower than fp32: one (4, 2560) x (2560, 512) product
took 111 ms (int8pack) and 1.05 ms (bf16) against 0.45 ms (fp32), while fp16 took 0.16 ms and
dynamic int8 0.10 ms.

Example:
    >>> w, b = torch.randn(64, 32), torch.randn(64)
    >>> x = torch.randn(4, 32)
    >>> lin = PackedLinear(w, b, "fp16")
    >>> ref = x @ w.half().float().t() + b  # the fp16 weight, dequantised by hand
    >>> torch.allclose(lin(x), ref, atol=1e-4)
    True
"""

from __future__ import annotations

import warnings

import torch
from torch import Tensor

__all__ = ["WEIGHT_FORMATS", "PackedLinear", "check_weight_format", "int8_scales"]

#: the weight formats a prepared sampling path accepts
WEIGHT_FORMATS = ("fp32", "fp16", "int8")

# torch marks its tensor-held fbgemm fp16 ops deprecated (a warning at their first call) but
# still ships them; where a release drops them, quantized::linear_dynamic_fp16 takes over
_TENSOR_FP16 = hasattr(torch, "fbgemm_linear_fp16_weight_fp32_activation")
warnings.filterwarnings("ignore", message=r"fbgemm_(pack_gemm_matrix|linear)_fp16\w* is deprecated")


def check_weight_format(value: str, key: str = "weights") -> str:
    """``value`` if it names a weight format, else a ValueError naming ``key`` and the choices.

    >>> check_weight_format("fp16", "plan_weights")
    'fp16'
    """
    if value not in WEIGHT_FORMATS:
        raise ValueError(f"{key} must be one of {', '.join(WEIGHT_FORMATS)}; got {value!r}")
    return value


def int8_scales(weight: Tensor) -> Tensor:
    """One symmetric int8 scale per output row: ``max |w_row| / 127`` (1 for an all-zero row).

    >>> int8_scales(torch.tensor([[254.0, -1.0], [0.0, 0.0]])).tolist()
    [2.0, 1.0]
    """
    amax = weight.detach().abs().amax(dim=1).to(torch.float64)
    return torch.where(amax > 0, amax / 127, torch.ones_like(amax))


class PackedLinear:
    """``x (M, K) -> x @ weight.t() + bias`` with ``weight (N, K)`` held in ``fmt``.

    ``"fp32"`` keeps a view of ``weight`` (a later in-place change of the parameter shows
    through); ``"fp16"`` and ``"int8"`` pack a copy once, here (see the module docstring for
    what each computes). Inference only: the packed formats carry no gradient.

    Example:
        >>> w = torch.tensor([[2.0, 0.0], [0.0, -1.0]])
        >>> PackedLinear(w, None, "fp32")(torch.tensor([[1.0, 3.0]])).tolist()
        [[2.0, -3.0]]
    """

    def __init__(self, weight: Tensor, bias: Tensor | None, fmt: str = "fp32") -> None:
        self.fmt = check_weight_format(fmt)
        self.out_features, self.in_features = weight.shape
        if fmt == "fp32":
            self.weight_t, self.bias = weight.t(), bias
            return
        w = weight.detach().float().contiguous()
        b = None if bias is None else bias.detach().float().contiguous()
        if fmt == "fp16":
            if _TENSOR_FP16:
                self.packed = torch.fbgemm_pack_gemm_matrix_fp16(w)
                self.bias = b if b is not None else w.new_zeros(w.shape[0])  # it needs one
            else:
                self.packed = torch.ops.quantized.linear_prepack_fp16(w, b)
            return
        scales = int8_scales(w)
        zeros = torch.zeros(len(scales), dtype=torch.long)
        with warnings.catch_warnings():
            # the quantized-tensor constructors warn that they are deprecated; fbgemm's
            # packing still takes one, and nothing else of them is used
            warnings.simplefilter("ignore", UserWarning)
            wq = torch.quantize_per_channel(w, scales, zeros, 0, torch.qint8)
        self.packed = torch.ops.quantized.linear_prepack(wq, b)

    def __call__(self, x: Tensor) -> Tensor:
        if self.fmt == "fp32":
            if self.bias is None:
                return x @ self.weight_t
            return torch.addmm(self.bias, x, self.weight_t)
        if x.dtype != torch.float32:
            raise TypeError(f"a {self.fmt} PackedLinear takes float32 input, got {x.dtype}")
        x = x.contiguous()
        if self.fmt == "fp16":
            if _TENSOR_FP16:
                return torch.fbgemm_linear_fp16_weight_fp32_activation(x, self.packed, self.bias)
            return torch.ops.quantized.linear_dynamic_fp16(x, self.packed)
        return torch.ops.quantized.linear_dynamic(x, self.packed, True)  # reduce_range (x86)
