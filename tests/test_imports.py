"""What choosing a batch imports: nothing that only costs start-up time (issue 8's suggest).

``codesign-bo campaign suggest`` is a fresh process per batch; SciPy's stats package (0.3 s)
and SymPy through ``torch.broadcast_shapes`` (0.3 s) are not needed to fit the GP and choose a
penalized batch, so they must not be imported on that path.
"""

from __future__ import annotations

import subprocess
import sys

import torch
from gpytorch.kernels import RBFKernel, ScaleKernel
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo.bo.surrogate import OutputScaleKernel

shape = st.lists(st.integers(1, 3), max_size=3)


@settings(max_examples=60, deadline=None)
@given(outer=shape, inner=shape)
def test_output_scale_kernel_broadcasts_like_torch(outer, inner):
    base = RBFKernel(batch_shape=torch.Size(inner))
    try:
        want = torch.broadcast_shapes(torch.Size(outer), torch.Size(inner))
    except RuntimeError:
        want = None
    if want is None:  # ScaleKernel's own batch shape must broadcast with the base kernel's
        return
    ours = OutputScaleKernel(base, batch_shape=torch.Size(outer))
    theirs = ScaleKernel(base, batch_shape=torch.Size(outer))
    assert ours.batch_shape == theirs.batch_shape == want
    assert ours.outputscale.shape == theirs.outputscale.shape


def test_choosing_a_batch_imports_nothing_heavy():
    code = """
import sys
from codesign_bo import BatchBayesianOptimizer, Space
space = Space({"a": (0.0, 1.0), "b": (-1.0, 1.0)})
opt = BatchBayesianOptimizer(space, batch_size=3, seed=1, failures="feasibility")
for _ in range(3):
    *flown, crashed = opt.ask()  # one design of each batch fails (the feasibility GP)
    opt.tell(flown, [(d["a"] - 0.3) ** 2 + d["b"] ** 2 for d in flown])
    opt.tell_failed([crashed], ["crashed"])
heavy = ("scipy.stats", "sympy")
print(sorted(m for m in heavy if m in sys.modules))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
