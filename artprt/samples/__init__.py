"""What shows artprt working: the procedural sample character, its glTF playback
(videos, stills, comparisons), `artprt demo`, the desktop viewer and the three.js page."""
