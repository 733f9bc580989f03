"""The two vehicle models behind one compiled entry point, so the integrator calls a plain (cacheable) function.

``MODEL_FLEXIBLE``: the floating-frame flexible multibody model (``flexible.py``); ``MODEL_RIGID``: the
Newton-Euler rigid body (``rigid.py``); ``MODEL_FLEXIBLE_REFERENCE``: the flexible model by its plain point-wise
assembly (``flexible_reference.py``), which the integrator then solves densely: for the tests only.  Both fill the same (M, f, K_t, C_t) system.
"""

from __future__ import annotations

from .flexible import assemble_flexible
from .flexible_reference import assemble_flexible_reference
from .jit import kernel
from .rigid import assemble_rigid

MODEL_FLEXIBLE, MODEL_RIGID = 0, 1
MODEL_FLEXIBLE_REFERENCE = 2  # the flexible model by the point-wise reference assembly and a dense solve (tests)


@kernel
def assemble_model(model, flex, rigid, pos, quat, vel, omega, q, qd, rotor, mass, rhs, kt, ct, work):
    """Assemble the selected model's equations of motion at one state (see ``flexible.assemble_flexible``).

    ``work``: ``flexible.workspace(layout)``.  Both models write only the block-arrow pattern of M, K_t
    and C_t (the rigid one only the 6 x 6): pass arrays that are zero elsewhere.
    """
    if model == MODEL_FLEXIBLE:
        assemble_flexible(pos, quat, vel, omega, q, qd, rotor, flex, mass, rhs, kt, ct, work)
    elif model == MODEL_FLEXIBLE_REFERENCE:
        assemble_flexible_reference(pos, quat, vel, omega, q, qd, rotor, flex, mass, rhs, kt, ct, work)
    else:
        assemble_rigid(pos, quat, vel, omega, q, qd, rotor, rigid, mass, rhs, kt, ct, work)
