"""The one error type of the .prt format."""


class FormatError(ValueError):
    """A .prt file (or tensors about to become one) that breaks the format.

    ``str`` is ``FILE: FIELD: problem`` on one line: characters a hostile file could use
    to break the line (newlines, control codes) are escaped. ``field`` is a tensor name,
    a metadata key or a container part such as ``header``.
    """

    def __init__(self, file, field, message):
        self.file, self.field, self.message = str(file), field, message
        text = f"{file}: {field}: {message}" if field else f"{file}: {message}"
        super().__init__(text if text.isprintable() else text.encode("unicode_escape").decode("ascii"))
