"""A stand-in for a CUDA device on a machine without one, for tests of where tensors live.

PyTorch refuses, on a real GPU, any op that mixes a CUDA tensor with a CPU one (but for a CPU
scalar, or CPU indices), any numpy() of a CUDA tensor and any CUDA draw from a CPU generator;
code that never ran on a GPU breaks there first. Inside `stand_in_cuda()`, `--device cuda`
gives tensors of the `DeviceTensor` type below, which compute on the CPU and are refused by
those same rules, so a trainer's whole CUDA path runs here and is held to them.

What it cannot show: CUDA's own kernels and their numerics, autocast on CUDA (a CUDA autocast
region is disabled here, with PyTorch's warning), NCCL, and the fused / foreach optimizer paths
PyTorch picks for CUDA tensors.
"""
from __future__ import annotations

import contextlib

import torch
from torch.overrides import TorchFunctionMode
from torch.utils._python_dispatch import TorchDispatchMode, _disable_current_modes
from torch.utils._pytree import tree_flatten, tree_map

aten = torch.ops.aten
# The device the wrapper reports. A CUDA device type would make PyTorch's C++ start the CUDA
# runtime in its device guards (and fail without a driver); meta's guard does nothing, and the
# rules below decide what counts as "on the GPU".
STAND_IN = torch.device("meta")
# Indexing a CUDA tensor accepts CPU index tensors (they are copied over).
INDEXING = {aten.index.Tensor, aten.index_put.default, aten.index_put_.default, aten._index_put_impl_.default}
NO_NUMPY = "can't convert cuda:0 device type tensor to numpy. Use Tensor.cpu() to copy the tensor to host memory first."


class DeviceTensor(torch.Tensor):
    """A tensor "on the GPU": its values in `inner`, a CPU tensor of the same shape."""

    inner: torch.Tensor
    __torch_function__ = torch._C._disabled_torch_function_impl  # results keep their own type

    @staticmethod
    def __new__(cls, inner: torch.Tensor):
        t = torch.Tensor._make_wrapper_subclass(cls, inner.size(), strides=inner.stride(),
                                                storage_offset=inner.storage_offset(), dtype=inner.dtype,
                                                layout=inner.layout, device=STAND_IN,
                                                requires_grad=inner.requires_grad)
        t.inner = inner
        return t

    def __repr__(self) -> str:
        return f"DeviceTensor({self.inner!r})"

    @classmethod
    def __torch_dispatch__(cls, func, types, args=(), kwargs=None):
        raise RuntimeError(f"{func} on a stand-in CUDA tensor outside stand_in_cuda()")


def _is_cuda(d) -> bool:
    if isinstance(d, torch.device):
        return d.type == "cuda"
    return isinstance(d, str) and (d == "cuda" or d.startswith("cuda:"))


def _to_stand_in(v):
    return STAND_IN if _is_cuda(v) else v


class _Moves(TorchFunctionMode):
    """Every device named cuda becomes the stand-in's before PyTorch's C++ sees it."""

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func is torch.Tensor.cuda:
            return args[0].to(STAND_IN)
        on_device = bool(args) and isinstance(args[0], DeviceTensor)
        if on_device and func in (torch.Tensor.numpy, torch.Tensor.__array__):
            raise TypeError(NO_NUMPY)
        if on_device and func is torch.Tensor.__reduce_ex__:
            return args[0].cpu().__reduce_ex__(*args[1:])  # saved as torch.load(map_location="cpu") reads a GPU's
        if on_device and func is torch.Tensor.tolist:
            return args[0].cpu().tolist()
        args = tuple(_to_stand_in(v) for v in args)
        kwargs = {k: _to_stand_in(v) for k, v in kwargs.items()}
        return func(*args, **kwargs)


class _Rules(TorchDispatchMode):
    """Each op computed on the CPU values, under the GPU's rules for where its inputs live."""

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        named = kwargs.get("device")
        out_cuda = None if named is None else torch.device(named).type == STAND_IN.type
        checked = (args[:1] + args[2:]) if func in INDEXING else (args, kwargs)
        tensors = [t for t in tree_flatten(checked)[0] if isinstance(t, torch.Tensor)]
        cuda = any(isinstance(t, DeviceTensor) for t in tensors)
        # A CPU scalar (0-dim) goes along with CUDA tensors; any other CPU tensor does not.
        cpu = [t for t in tensors if not isinstance(t, DeviceTensor) and t.dim() > 0]
        if func is aten.copy_.default:
            out_cuda = isinstance(args[0], DeviceTensor)  # copies cross devices, into dst's
        elif cuda and cpu:
            raise RuntimeError(f"{func}: Expected all tensors to be on the same device, but found at least "
                               f"two devices, cuda:0 and cpu! (CPU tensor of shape {tuple(cpu[0].shape)})")
        out_cuda = cuda if out_cuda is None else out_cuda
        gen = kwargs.get("generator")
        if out_cuda and gen is not None and gen.device.type == "cpu":
            raise RuntimeError(f"{func}: Expected a 'cuda' device type for generator but found 'cpu'")
        wrapped = {id(t.inner): t for t in tree_flatten((args, kwargs))[0] if isinstance(t, DeviceTensor)}
        unwrap = lambda t: t.inner if isinstance(t, DeviceTensor) else t  # noqa: E731
        if named is not None:
            kwargs = dict(kwargs, device=torch.device("cpu"))
        out = func(*tree_map(unwrap, args), **tree_map(unwrap, kwargs))

        def wrap(t):
            if not isinstance(t, torch.Tensor) or not out_cuda:
                return t
            mine = wrapped.get(id(t))  # an in-place op hands back its input
            return DeviceTensor(t) if mine is None else mine

        return tree_map(wrap, out)


@contextlib.contextmanager
def stand_in_cuda():
    """`--device cuda` on the CPU under the GPU's placement rules (the module's docstring).
    ONNX export runs with the stand-in suspended: its tracer cannot see through the modes, and
    a stand-in tensor left in an exported module still fails there (outside the modes)."""
    export = torch.onnx.export

    def suspended(*args, **kwargs):
        with _disable_current_modes(), torch._C.DisableTorchFunction():
            return export(*args, **kwargs)

    torch.onnx.export = suspended
    try:
        with _Moves(), _Rules():
            yield
    finally:
        torch.onnx.export = export


@contextlib.contextmanager
def available():
    """torch.cuda.is_available() true while inside: only around a trainer's own check, since
    PyTorch's optimizers ask it too and would then query the (absent) CUDA runtime."""
    real = torch.cuda.is_available
    torch.cuda.is_available = lambda: True
    try:
        yield
    finally:
        torch.cuda.is_available = real
