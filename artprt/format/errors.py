"""The base of every bad-input error, the one error type of the .prt format, and the
escaping of text read from files."""


class ArtprtError(ValueError):
    """Bad input of any kind (a file, an option, an argument): ``str`` is one line that
    names what is wrong. Every room's error derives from it, so the CLI catches one type."""


class FormatError(ArtprtError):
    """A .prt file (or tensors about to become one) that breaks the format.

    ``str`` is ``FILE: FIELD: problem`` on one line: characters a hostile file could use
    to break the line (newlines, control codes) are escaped. ``field`` is a tensor name,
    a metadata key or a container part such as ``header``.
    """

    def __init__(self, file, field, message):
        self.file, self.field, self.message = str(file), field, message
        super().__init__(printable(f"{file}: {field}: {message}" if field else f"{file}: {message}"))


def printable(text):
    """``text`` with every unprintable character escaped (``\\n``, ``\\x1b``, ``\\u2028``):
    names from a file then cannot forge a second line or drive the terminal."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)
