"""The files layer: teacher files (``teacher``: .npz and .csv, checked before they are trusted) and the
writing of outputs (``files``: atomic writes, the checks that no two outputs are one file and that
nothing a user had is overwritten). Its name is not exported by ``from mosaic_drake import *``, so it
never shadows the standard library's ``io``.
"""

__all__ = ["files", "teacher"]
