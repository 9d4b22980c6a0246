"""viewer/errors.py: the one-line form of a library's error."""

from viewer.errors import first_line


def test_first_line_of_an_exception():
    assert first_line(ValueError("bad header\n  at byte 12\n")) == "bad header"
    assert first_line(RuntimeError("\n\n   eglInitialize failed  \nmore")) == "eglInitialize failed"
    assert first_line(KeyError()) == "KeyError" and first_line(OSError(" \n ")) == "OSError"
    assert first_line(KeyError("accessors")) == "'accessors'"  # str() of the exception, as printed
