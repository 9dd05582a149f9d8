"""The vector backend: hand-written LLVM vector IR for the 2-D mean-field harmonic steps.

Imported only when a run selects it (``IntegratorSettings.uses_vector_kernel``);
the scalar steppers, 3-D and the contact drag never import it.  The IR uses
llvmlite internals (``lanes.gather_rows``) and is tested against
:data:`LLVMLITE_TESTED`; if it fails to compile, :class:`simcore.runner.Runner`
says so once and runs the scalar stepper instead.

``lanes``       portable vector IR building blocks
``pairpass``    the pair physics in lanes (``PairLanes``), the pair-row pass, the move
``bubblepass``  the group kernels (each pair from both sides, one pass per step)
``steppers``    the vector steppers over those kernels
``chebyshev``   ``rkc`` with its stages' forces by the group kernels
"""
#: the llvmlite releases the vector IR is tested against (pyproject.toml pins the same range)
LLVMLITE_TESTED = ">=0.44,<0.51"

#: from this many bubbles on, the vector steppers take the group kernels of :mod:`.bubblepass` (each pair
#: evaluated from both sides, no row buffer, no pull), below it the pair rows of :mod:`.pairpass`, whose
#: fixed costs per step are lower (measurements: benchmarks/results/step.csv, docs/performance.md).
#: Boxes too narrow for fixed periodic images (:func:`.bubblepass.fixed_images_valid`) take the pair rows; ``rkc``,
#: which has no pair-row stepper, takes its scalar stepper there and below its entry here.
GROUP_MIN_BUBBLES = {"euler": 64, "trapezoid-block": 64, "trapezoid-jacobi": 64, "rkc": 64}
