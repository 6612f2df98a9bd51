"""Structured text: the translator from plc/ (translate.py) and the interpreter of what it emits
(interp.py)."""
