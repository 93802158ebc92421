"""The DNN and ReactHD baselines in the firmware's integer form, with bit-exact Python references
of firmware/src/dnn_int8.c and firmware/src/reacthd.c, and C emitters for their data.

DNN: batch norm folded into the Linear before it, int8 weights per layer, int32 bias and
accumulators, LeakyReLU as a Q15 multiply, requantization to int8 by a Q31 multiplier and a shift
(the CMSIS-NN scheme). Input: s_q15 >> 8, i.e. int8 with scale 1/128.

ReactHD: h = cos(B s + b) computed as the NavHD sine (`sin_q14`, which reads 16384 sin - 0.5) at
phase B s + b + pi / 2, scores = M h
with int8 M and 64-bit accumulators (n = 5000 products overflow 32 bits), clamped to int32.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from navhd.export.fixed_point import sin_q14

if TYPE_CHECKING:
    from navhd.models import DNN

LEAKY_Q15_ONE = 32768


@dataclass
class Int8Layer:
    w: np.ndarray  # [out, in] int8
    bias: np.ndarray  # [out] int32
    mult_q31: int
    shift: int
    slope_q15: int
    acc_scale: float  # float value of one accumulator unit


def fold_dnn(model: DNN) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(W [out, in], b [out], negative slope or 0 for the last) per Linear, batch norm folded."""
    mods = list(model.layers)
    layers = []
    i = 0
    while i < len(mods):
        lin = mods[i]
        if not isinstance(lin, nn.Linear):
            raise ValueError(f"expected Linear at {i}, got {type(lin).__name__}")
        W = lin.weight.detach().double().numpy().copy()
        b = lin.bias.detach().double().numpy().copy()
        slope = 0.0
        i += 1
        while i < len(mods) and not isinstance(mods[i], nn.Linear):
            m = mods[i]
            if isinstance(m, nn.BatchNorm1d):
                if (m.weight is None or m.bias is None or m.running_mean is None
                        or m.running_var is None):
                    raise ValueError("cannot fold a BatchNorm1d without affine parameters "
                                     "and running statistics")
                g = m.weight.detach().double().numpy() / np.sqrt(
                    m.running_var.detach().double().numpy() + m.eps)
                W = W * g[:, None]
                b = (b - m.running_mean.detach().double().numpy()) * g + m.bias.detach(
                ).double().numpy()
            elif isinstance(m, nn.LeakyReLU):
                slope = float(m.negative_slope)
            elif not isinstance(m, nn.Dropout):
                raise ValueError(f"cannot fold {type(m).__name__}")
            i += 1
        layers.append((W, b, slope))
    return layers


def _requant_params(real: float) -> tuple[int, int]:
    if not 0 < real < 1:
        raise ValueError(f"requantization scale {real} outside (0, 1)")
    shift = 0
    while real * 2**shift < 0.5:
        shift += 1
    mult = round(real * 2 ** (31 + shift))
    if mult >= 2**31:  # rounding reached 1.0
        mult, shift = mult // 2, shift - 1
    return mult, shift


def quantize_dnn(model: DNN, calibration: np.ndarray) -> list[Int8Layer]:
    """Int8 layers; activation scales from the float activations on `calibration` [N, d]."""
    folded = fold_dnn(model)
    in_scale = 1 / 128
    x = torch.from_numpy(np.asarray(calibration, dtype=np.float64))
    out = []
    for idx, (W, b, slope) in enumerate(folded):
        last = idx == len(folded) - 1
        w_scale = (float(np.max(np.abs(W))) or 1.0) / 127
        acc_scale = in_scale * w_scale
        y = x @ torch.from_numpy(W).T + torch.from_numpy(b)
        if not last:
            y = torch.where(y < 0, y * slope, y)
        wq = np.clip(np.rint(W / w_scale), -127, 127).astype(np.int8)
        bias = np.rint(b / acc_scale).astype(np.int64)
        if np.any(np.abs(bias) >= 2**31):
            raise ValueError("bias does not fit int32")
        if last:
            mult, shift = 0, 0
            out_scale = acc_scale
        else:
            out_scale = (float(y.abs().max()) or 1.0) / 127
            mult, shift = _requant_params(acc_scale / out_scale)
        out.append(Int8Layer(wq, bias.astype(np.int32), mult, shift,
                             0 if last else round(slope * LEAKY_Q15_ONE), acc_scale))
        x = y
        in_scale = out_scale
    return out


def pad_input_width(layers: list[Int8Layer]) -> list[Int8Layer]:
    """Zero-pad every layer's input width to a multiple of 4 (the C kernel loads 4 at a time)."""
    for L in layers:
        pad = -L.w.shape[1] % 4
        if pad:
            L.w = np.pad(L.w, ((0, 0), (0, pad)))
    return layers


def dnn_infer(layers: list[Int8Layer], s_q15: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bit-exact navhd_dnn_infer. Shapes: s_q15 [N, d] -> scores [N, k] int32, actions [N]."""
    act = np.atleast_2d(np.asarray(s_q15, dtype=np.int64)) >> 8
    for idx, L in enumerate(layers):
        if act.shape[1] < L.w.shape[1]:
            act = np.pad(act, ((0, 0), (0, L.w.shape[1] - act.shape[1])))
        acc = act @ L.w.astype(np.int64).T
        acc = ((acc + 2**31) % 2**32) - 2**31  # the kernel's uint32 SMLAD sum, as int32
        acc = acc + L.bias.astype(np.int64)
        acc = ((acc + 2**31) % 2**32) - 2**31
        if idx == len(layers) - 1:
            scores = acc.astype(np.int32)
            return scores, np.argmax(scores, axis=1)
        acc = np.where(acc < 0, (acc * L.slope_q15) >> 15, acc)
        act = np.clip((acc * L.mult_q31 + (1 << (30 + L.shift))) >> (31 + L.shift), -128, 127)
    raise ValueError("no layers")


@dataclass
class FixedReactHD:
    shift: int
    b_q: np.ndarray  # [n, d] int16
    b_phase: np.ndarray  # [n] uint16, quarter turn included
    m_q: np.ndarray  # [k, n] int8
    score_scale: float


def quantize_reacthd(B: np.ndarray, b: np.ndarray, M: np.ndarray) -> FixedReactHD:
    turns = np.asarray(B, dtype=np.float64) / (2 * math.pi)
    peak = float(np.max(np.abs(turns))) or 1.0
    frac_bits = min(17, math.floor(math.log2(32767 / peak)))
    b_q = np.clip(np.rint(turns * 2.0**frac_bits), -32768, 32767).astype(np.int16)
    phase = np.mod(np.asarray(b, dtype=np.float64) + math.pi / 2, 2 * math.pi) / (2 * math.pi)
    b_phase = (np.rint(phase * 65536).astype(np.int64) % 65536).astype(np.uint16)
    m_step = (float(np.max(np.abs(M))) or 1.0) / 127
    m_q = np.clip(np.rint(np.asarray(M) / m_step), -127, 127).astype(np.int8)
    return FixedReactHD(17 - frac_bits, b_q, b_phase, m_q, m_step / 16384)


def reacthd_infer(model: FixedReactHD, s_q15: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bit-exact navhd_reacthd_infer."""
    s = np.atleast_2d(np.asarray(s_q15, dtype=np.int64))
    acc = (s @ model.b_q.astype(np.int64).T) & 0xFFFFFFFF
    phase = ((acc << model.shift) + (model.b_phase.astype(np.int64) << 16)) & 0xFFFFFFFF
    h = sin_q14(phase)
    scores = np.clip(h @ model.m_q.astype(np.int64).T, -(2**31), 2**31 - 1).astype(np.int32)
    return scores, np.argmax(scores, axis=1)


# --- C emitters --------------------------------------------------------------------------------


def _c_array(ctype: str, name: str, values: np.ndarray, attrs: str = "") -> str:
    vals = [str(int(v)) for v in np.asarray(values).reshape(-1)]
    rows = ["    " + ", ".join(vals[i : i + 16]) + "," for i in range(0, len(vals), 16)]
    return (f"static const {ctype} {name}[{len(vals)}]{attrs} = {{\n" + "\n".join(rows)
            + "\n};")


def dnn_c_source(layers: list[Int8Layer], name: str) -> str:
    out = []
    for i, L in enumerate(layers):
        out.append(_c_array("int8_t", f"{name}_w{i}", L.w, " __attribute__((aligned(4)))"))
        out.append(_c_array("int32_t", f"{name}_b{i}", L.bias))
    out.append(f"static const navhd_dnn_t {name} = {{{len(layers)}, {{")
    for i, L in enumerate(layers):
        out.append(f"    {{{L.w.shape[1]}, {L.w.shape[0]}, {name}_w{i}, {name}_b{i}, "
                   f"{L.mult_q31}, {L.shift}, {L.slope_q15}}},")
    out.append("}};")
    return "\n".join(out)


def reacthd_c_source(model: FixedReactHD, name: str) -> str:
    n, d = model.b_q.shape
    k = model.m_q.shape[0]
    blocked = model.m_q.reshape(k, n // 4, 4).transpose(1, 0, 2)
    return "\n".join([
        _c_array("int16_t", f"{name}_b_q", model.b_q, " __attribute__((aligned(4)))"),
        _c_array("uint16_t", f"{name}_b_phase", model.b_phase),
        _c_array("int8_t", f"{name}_m_q", blocked, " __attribute__((aligned(4)))"),
        f"static const navhd_reacthd_t {name} = {{{n}, {d}, {k}, {model.shift}, {name}_b_q, "
        f"{name}_b_phase, {name}_m_q}};",
    ])


def seeded_baselines(seed: int = 0, d: int = 8, k: int = 4,
                     dnn_hidden: Sequence[int] = (256, 128, 64),
                     reacthd_n: int = 5000) -> tuple[list[Int8Layer], FixedReactHD]:
    """The two baselines at the paper's sizes, from seeded initial weights (instruction counts and
    memory do not depend on the values; the agreement of trained ones is not claimed here)."""
    from navhd.models import DNN, ReactHD

    torch.manual_seed(seed)
    dnn = DNN(d=d, k=k, hidden=tuple(dnn_hidden)).eval()
    rng = np.random.default_rng(seed)
    calib = rng.uniform(0, 1, size=(512, d))
    layers = pad_input_width(quantize_dnn(dnn, calib))
    react = ReactHD(n=reacthd_n, d=d, k=k)
    M = rng.normal(0, 1, size=(k, reacthd_n))  # an untrained ReactHD memory is all zeros
    fixed = quantize_reacthd(react.B.numpy(), react.b.numpy(), M)
    return layers, fixed
