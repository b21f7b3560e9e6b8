"""Readers and writers of other libraries' network formats (BIF), as spec dicts."""

from .bif import read_bif, write_bif

__all__ = ["read_bif", "write_bif"]
