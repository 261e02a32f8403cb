"""The storage layer: teacher files (``teacher``: .npz and .csv, checked before they are trusted) and the
writing of outputs (``files``: atomic writes, the checks that no two outputs are one file and that
nothing a user had is overwritten). It was named ``io`` before; renamed, no
import of it can be mistaken for, or shadow, the standard library's ``io``.
"""

__all__ = ["files", "teacher"]
