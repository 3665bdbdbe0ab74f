"""The response engine: the modal system a model returns, the compiled kernels, and the
batched forced and frequency response with exact peaks.

The engine knows models only through the :class:`~patopt.engine.modal.ModalSystem` they
return, which is why it sits below ``patopt.models`` in the layers.

- :mod:`patopt.engine.modal`: :class:`ModalSystem` (poles, residues, forcing).
- :mod:`patopt.engine.kernels`: the numba kernels (they import nothing of patopt).
- :mod:`patopt.engine.response`: :func:`forced_response`, :func:`frequency_response`.
- :mod:`patopt.engine.checks`: argument checks shared by the numerical layers.
"""
