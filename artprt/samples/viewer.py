"""``artprt view``: the character playing a clip in a window, with a light you can turn.

Keys: ← / → turn the light about +y, ↑ / ↓ orbit the camera, 1 artprt, 2 unshadowed,
3 static ambient occlusion (the rest pose's occlusion times unshadowed light), space
pauses, Esc quits. Needs a display and pyglet (``pip install 'artprt[viewer]'``);
without a display it says so and stops before opening anything.
"""

import os
import time
from math import pi

import numpy as np

from ..exporter.baselines import ambient_occlusion
from ..exporter.light_sources import load_light_source
from ..exporter.textures import base_color_images
from ..runtime.render import Renderer
from ..preview.camera import Camera, CrowdLayout
from ..preview.pictures import exposure_for, unshadowed_radiance
from .playback import PlaybackError, clip_times, open_clip

MODES = ("artprt", "unshadowed", "static AO")


def display_available():
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def view(source, asset, clip_name, light="sky", size=(960, 720)):
    """Open the viewer window and run until it is closed."""
    if not display_available():
        raise PlaybackError("no display (DISPLAY and WAYLAND_DISPLAY are unset): "
                            "use artprt play to render a video instead")
    try:
        import moderngl
        import pyglet
    except ImportError:
        raise PlaybackError("the viewer needs pyglet: pip install 'artprt[viewer]'") from None
    character, clip = open_clip(source, asset, clip_name)
    lighting = load_light_source(light, order=character.sh_order)
    config = pyglet.gl.Config(major_version=4, minor_version=3, forward_compatible=True, double_buffer=True)
    window = pyglet.window.Window(*size, caption=f"artprt: {character.name} — {clip.name}", config=config)
    ctx = moderngl.create_context()
    renderer = Renderer(character, size, ctx=ctx, textures=base_color_images(source))
    camera = Camera.framing(character, CrowdLayout.single(clip), clip_times(clip.duration, 30.0), size)
    occlusion = _rest_occlusion(character)
    state = {"mode": 0, "light": 0.0, "orbit": 0.0, "paused": False, "time": 0.0, "last": time.perf_counter()}
    instance = character.new_instances()
    clip.sample(0.0, out=instance.poses[0])
    character.evaluate(instance, lighting)
    renderer.exposure = exposure_for(instance.radiance[0])  # fixed on the first frame, then held

    @window.event
    def on_key_press(symbol, _modifiers):
        keys = pyglet.window.key
        turns = {keys.LEFT: ("light", -pi / 12), keys.RIGHT: ("light", pi / 12),
                 keys.UP: ("orbit", pi / 12), keys.DOWN: ("orbit", -pi / 12)}
        if symbol in turns:
            name, step = turns[symbol]
            state[name] += step
        elif symbol in (keys._1, keys._2, keys._3):
            state["mode"] = (keys._1, keys._2, keys._3).index(symbol)
            window.set_caption(f"artprt: {character.name} — {clip.name} — {MODES[state['mode']]}")
        elif symbol == keys.SPACE:
            state["paused"] = not state["paused"]

    @window.event
    def on_draw():
        now = time.perf_counter()
        if not state["paused"]:
            state["time"] = (state["time"] + now - state["last"]) % max(clip.duration, 1e-6)
        state["last"] = now
        clip.sample(state["time"], out=instance.poses[0])
        character.evaluate_weights(instance, lighting.rotated_about_y(state["light"]))
        renderer.set_palette(instance.palette)
        if state["mode"] == 0:
            renderer.show(instance)  # the block weights, and a capsule prior's capsules and light
        elif state["mode"] == 1:
            renderer.set_unshadowed(instance.world_lights)
        else:
            character.skin(instance)
            renderer.set_vertex_radiance(unshadowed_radiance(character, instance) * occlusion)
        renderer.draw(camera.view_projection(state["orbit"]))
        ctx.copy_framebuffer(ctx.screen, renderer.framebuffer)

    pyglet.clock.schedule_interval(lambda _dt: None, 1 / 60)
    pyglet.app.run()
    renderer.release()


def _rest_occlusion(character):
    """Per-vertex ambient occlusion of the rest pose, a column ``(V, 1)``."""
    return np.clip(ambient_occlusion(character.transfer(character.rest_pose())), 0.0, 1.0)[:, None]
