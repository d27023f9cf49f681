"""Preview: what puts a character on screen or in a file for a person to look at.

Cameras and crowd layouts, pictures (exposure, error maps, labelled grids) and video
writing, used by the sample playback and viewer, the evaluation report and the CLI.
It imports the runtime (and moderngl, matplotlib, Pillow and imageio where used),
never the exporter, and the runtime core never imports it.
"""

from ..format.errors import ArtprtError


class PreviewError(ArtprtError):
    """Bad preview input, with a one-line message naming the file or option."""
