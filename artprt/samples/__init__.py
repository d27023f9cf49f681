"""The procedural sample character and (later) the sample glTF playback."""
