"""C export of the MHE step: generate (CasADi code generation + a thin C API), build (make and
gcc against the CasADi wheel), load (ctypes), with a content hash so that an unchanged problem
is not rebuilt. See :mod:`mhe.export.functions`, :mod:`mhe.export.generate`,
:mod:`mhe.export.build`, :mod:`mhe.export.load`.
"""
