"""The one error type of the .prt format."""


class FormatError(ValueError):
    """A .prt file (or tensors about to become one) that breaks the format.

    ``str`` is ``FILE: FIELD: problem``; ``field`` is a tensor name, a metadata key or a
    container part such as ``header``.
    """

    def __init__(self, file, field, message):
        self.file, self.field, self.message = str(file), field, message
        super().__init__(f"{file}: {field}: {message}" if field else f"{file}: {message}")
