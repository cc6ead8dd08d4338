"""Warp kernel source for vibsand (installed as ``vibsand.kernels``).

One module per physical effect; each states its equation and exposes its term as a
``@wp.func``. ``step.py`` assembles the right-hand side as a sum of named terms inside a
kernel factory keyed on the scene's effect set, so a disabled effect is absent from the
generated code.
"""
