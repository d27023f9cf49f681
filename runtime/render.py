"""The GPU path: skinning and PRT shading in a moderngl vertex shader.

Per frame the CPU uploads two small buffers: the joint palette (P mat4) and the folded
pose-and-lighting weights W (K RGB per block, see ``TransferModel.lighting_weights``),
which the shader reads as ``light[]`` (``weights[]`` there are the skin weights). Each
vertex blends its palette matrices, turns its normal by the cofactor, and sums its row
of the vertex basis against its block's W: radiance = albedo/π · Σ_k B[v, k] W[b_v, k],
exactly the CPU ``Character.evaluate`` (a global basis is one block). The fragment
shader multiplies in the base colour texture.

The same program also draws an uploaded per-vertex radiance (``"vertex"``): ground
truth, unshadowed or an error map for comparisons, and the full model's shading, which
has no vertex basis to sum.

moderngl is imported here only; on a machine without a GPU, Mesa's llvmpipe runs it
headless through EGL.
"""

import numpy as np

PRT, VERTEX = "prt", "vertex"

_VERTEX_SHADER = """
#version 430
in vec3 in_position;
in vec3 in_normal;
in vec2 in_texcoord;
in vec3 in_albedo;  // base colour factor / pi
layout(std430, binding = 0) readonly buffer Palette { mat4 palette[]; };
layout(std430, binding = 1) readonly buffer Joints { uint joints[]; };
layout(std430, binding = 2) readonly buffer Weights { float weights[]; };
layout(std430, binding = 3) readonly buffer Basis { float basis[]; };
layout(std430, binding = 4) readonly buffer Light { vec4 light[]; };
layout(std430, binding = 5) readonly buffer Blocks { uint blocks[]; };
uniform int source;  // 0: basis x light (PRT), 1: light[vertex] is the radiance
uniform mat4 view_projection;
out vec3 v_position;
out vec3 v_normal;
out vec3 v_radiance;
out vec2 v_texcoord;

void main() {
    mat4 m = mat4(0.0);
    for (int i = 0; i < INFLUENCES; ++i) {
        int k = gl_VertexID * INFLUENCES + i;
        m += weights[k] * palette[joints[k]];
    }
    vec4 position = m * vec4(in_position, 1.0);
    mat3 a = mat3(m);
    mat3 cofactor = mat3(cross(a[1], a[2]), cross(a[2], a[0]), cross(a[0], a[1]));
    float handedness = dot(a[0], cross(a[1], a[2])) < 0.0 ? -1.0 : 1.0;
    v_normal = normalize(handedness * (cofactor * in_normal));
    vec3 irradiance = vec3(0.0);
    if (source == 0) {
        int row = gl_VertexID * COMPONENTS;
        int weights_row = int(blocks[gl_VertexID]) * COMPONENTS;  // its block's K weights
        for (int k = 0; k < COMPONENTS; ++k) irradiance += basis[row + k] * light[weights_row + k].rgb;
        v_radiance = in_albedo * irradiance;
    } else {
        v_radiance = light[gl_VertexID].rgb;
    }
    v_position = position.xyz;
    v_texcoord = in_texcoord;
    gl_Position = view_projection * position;
}
"""

_FRAGMENT_SHADER = """
#version 430
in vec3 v_position;
in vec3 v_normal;
in vec3 v_radiance;
in vec2 v_texcoord;
uniform sampler2D base_color;
uniform bool textured;
uniform float exposure;
out vec4 color;

vec3 srgb_to_linear(vec3 c) {
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(0.04045, c));
}
vec3 linear_to_srgb(vec3 c) {
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, c));
}

void main() {
    vec3 radiance = v_radiance;
    if (textured) radiance *= srgb_to_linear(texture(base_color, v_texcoord).rgb);
    color = vec4(linear_to_srgb(clamp(radiance * exposure, 0.0, 1.0)), 1.0);
}
"""


def create_context():
    """A headless OpenGL 4.3+ context: EGL first (no display needed), then the default."""
    import moderngl

    try:
        return moderngl.create_context(standalone=True, backend="egl", require=430)
    except Exception:  # noqa: BLE001 - any EGL failure falls back to the platform default
        return moderngl.create_context(standalone=True, require=430)


class Renderer:
    """Draws one :class:`~artprt.runtime.Character` with its transfer model on the GPU.

    ``textures`` maps a material index to its base colour image ``(H, W, 3|4)`` uint8
    (sRGB, glTF orientation: first row at the top). Call :meth:`set_pose` and
    :meth:`set_weights` (or :meth:`set_vertex_radiance`) each frame, then
    :meth:`render` or :meth:`capture`.
    """

    def __init__(self, character, size=(640, 480), ctx=None, textures=None, samples=4):
        import moderngl

        self.character, self.size = character, tuple(size)
        self._own_context = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        mesh, model = character.mesh, character.model
        self.vertex_count, self.influences = mesh.vertex_count, mesh.joints.shape[1]
        rows = None if model is None else model.vertex_rows()
        self.components = 0 if rows is None else rows[0].shape[1]
        defines = f"#define INFLUENCES {self.influences}\n#define COMPONENTS {max(self.components, 1)}\n"
        vertex_shader = _VERTEX_SHADER.replace("#version 430\n", "#version 430\n" + defines)
        self.program = self.ctx.program(vertex_shader=vertex_shader, fragment_shader=_FRAGMENT_SHADER)
        self.capture_program = self.ctx.program(vertex_shader=vertex_shader,
                                                varyings=["v_position", "v_normal", "v_radiance"])
        # the light buffer's rows: the weights, or a radiance per vertex
        light_rows = max(self.vertex_count, 0 if rows is None else model.weight_shape[0])
        self._light = np.zeros((light_rows, 4), np.float32)
        self._storage = self._storage_buffers(character, rows)
        self._palette = np.empty((mesh.palette_size, 4, 4), np.float32)
        self._vertices = self._vertex_buffer(character)
        self._draws = self._material_draws(character, textures or {})
        self.source = PRT
        self._capture = self.ctx.buffer(reserve=self.vertex_count * 9 * 4)
        self._capture_vao = self.ctx.vertex_array(self.capture_program, self._attributes(self.capture_program))
        self._framebuffers(samples)
        self.exposure = 1.0
        self.view_projection = np.eye(4)
        self._moderngl = moderngl

    def _storage_buffers(self, character, rows):
        mesh = character.mesh
        basis, blocks = ((np.zeros(1, np.float32), np.zeros(1, np.uint32)) if rows is None else rows)
        return {
            0: self.ctx.buffer(reserve=mesh.palette_size * 64),
            1: self.ctx.buffer(np.ascontiguousarray(mesh.joints, dtype=np.uint32).tobytes()),
            2: self.ctx.buffer(np.ascontiguousarray(mesh.weights, dtype=np.float32).tobytes()),
            3: self.ctx.buffer(np.ascontiguousarray(basis, dtype=np.float32).tobytes()),
            4: self.ctx.buffer(reserve=self._light.nbytes),
            5: self.ctx.buffer(np.ascontiguousarray(blocks, dtype=np.uint32).tobytes()),
        }

    def _vertex_buffer(self, character):
        mesh = character.mesh
        texcoords = character.texcoords if character.texcoords is not None else np.zeros((mesh.vertex_count, 2))
        data = np.hstack([mesh.positions, mesh.normals, texcoords, character.albedo_over_pi]).astype(np.float32)
        return self.ctx.buffer(np.ascontiguousarray(data).tobytes())

    def _attributes(self, program):
        names = ["in_position", "in_normal", "in_texcoord", "in_albedo"]
        layout = " ".join(f"{n}f" if name in program else f"{n * 4}x"
                          for name, n in zip(names, (3, 3, 2, 3)))
        return [(self._vertices, layout, *[name for name in names if name in program])]

    def _material_draws(self, character, textures):
        """Triangles grouped by the material of their first vertex: one draw (and one
        texture) per material."""
        triangles = character.mesh.triangles
        materials = character.material_index[triangles[:, 0]] if character.material_index is not None \
            else np.full(len(triangles), -1)
        order = np.argsort(materials, kind="stable")
        self._indices = self.ctx.buffer(np.ascontiguousarray(triangles[order], dtype=np.uint32).tobytes())
        self.vao = self.ctx.vertex_array(self.program, self._attributes(self.program), self._indices, 4)
        draws = []
        values, starts, counts = np.unique(materials[order], return_index=True, return_counts=True)
        for material, start, count in zip(values, starts, counts):
            image = textures.get(int(material))
            texture = None if image is None else self._texture(image)
            draws.append((int(start) * 3, int(count) * 3, texture))
        return draws

    def _texture(self, image):
        image = np.ascontiguousarray(image, dtype=np.uint8)
        if image.ndim == 2:
            image = np.repeat(image[..., None], 3, axis=2)
        texture = self.ctx.texture(image.shape[1::-1], image.shape[2], image.tobytes())
        texture.build_mipmaps()
        texture.repeat_x = texture.repeat_y = True
        return texture

    def _framebuffers(self, samples):
        samples = min(samples, self.ctx.max_samples)
        self._color = self.ctx.texture(self.size, 4)
        self._depth = self.ctx.depth_renderbuffer(self.size)
        self.framebuffer = self.ctx.framebuffer([self._color], self._depth)
        if samples > 1:
            self._msaa = self.ctx.framebuffer([self.ctx.renderbuffer(self.size, 4, samples=samples)],
                                              self.ctx.depth_renderbuffer(self.size, samples=samples))
        else:
            self._msaa = self.framebuffer

    # per frame -------------------------------------------------------------------------

    def set_pose(self, pose):
        """Upload the joint palette of ``pose``."""
        self._palette[...] = self.character.rig.palette(pose).transpose(0, 2, 1)  # column-major mat4
        self._storage[0].write(self._palette)

    def set_weights(self, weights):
        """PRT shading from the folded weights ``(K, 3)`` or ``(B·K, 3)`` of a frame
        (``frame.weights``); the full model's weights are per vertex already."""
        if self.components == 0:  # albedo / π folded in place, into the upload buffer
            np.multiply(weights, self.character.albedo_over_pi, out=self._light[:len(weights), :3])
            self._send(len(weights), VERTEX)
        else:
            self._upload_light(weights, PRT)

    def set_vertex_radiance(self, radiance):
        """Draw this per-vertex radiance ``(V, 3)`` instead (ground truth, unshadowed, a map)."""
        self._upload_light(radiance, VERTEX)

    def _upload_light(self, values, source):
        values = np.asarray(values)
        self._light[:len(values), :3] = values
        self._send(len(values), source)

    def _send(self, count, source):
        self._storage[4].write(self._light[:count])
        self.source = source

    def _bind(self, program):
        for binding, buffer in self._storage.items():
            buffer.bind_to_storage_buffer(binding)
        program["source"] = 0 if self.source == PRT else 1
        program["view_projection"].write(self.view_projection.T.astype(np.float32).tobytes())

    def render(self, view_projection, background=(0.08, 0.08, 0.1), textured=True):
        """The frame as an ``(H, W, 3)`` uint8 sRGB image, first row at the top
        (``textured=False`` leaves the base colour textures out, as for an error map)."""
        self.draw(view_projection, background, textured)
        pixels = np.frombuffer(self.framebuffer.read(components=3), np.uint8)
        return pixels.reshape(self.size[1], self.size[0], 3)[::-1]

    def draw(self, view_projection, background=(0.08, 0.08, 0.1), textured=True):
        """Draw the frame into :attr:`framebuffer`, read nothing back (a window blits it)."""
        self.view_projection = np.asarray(view_projection, dtype=np.float64)
        self._msaa.use()
        self.ctx.enable(self._moderngl.DEPTH_TEST)
        self._msaa.clear(*background, 1.0)
        self._bind(self.program)
        self.program["exposure"] = float(self.exposure)
        for first, count, texture in self._draws:
            self.program["textured"] = textured and texture is not None
            if textured and texture is not None:
                texture.use(0)
                self.program["base_color"] = 0
            self.vao.render(self._moderngl.TRIANGLES, vertices=count, first=first)
        if self._msaa is not self.framebuffer:
            self.ctx.copy_framebuffer(self.framebuffer, self._msaa)

    def capture(self):
        """Per-vertex ``(positions, normals, radiance)`` ``(V, 3)`` float32 as the vertex
        shader computes them (transform feedback): what tests compare with the CPU."""
        self.framebuffer.use()  # a draw needs a complete framebuffer, even with nothing drawn
        self._bind(self.capture_program)
        self._capture_vao.transform(self._capture, self._moderngl.POINTS, vertices=self.vertex_count)
        data = np.frombuffer(self._capture.read(), np.float32).reshape(self.vertex_count, 3, 3)
        return data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy()

    def release(self):
        """Free the GL objects (and the context, when the renderer made it)."""
        if self._own_context:
            self.ctx.release()
            return
        for resource in (*self._storage.values(), self._vertices, self._indices, self._capture, self.vao,
                         self._capture_vao, self.program, self.capture_program, self._color, self._depth):
            resource.release()


def look_at(eye, target, up=(0.0, 1.0, 0.0)):
    """The view matrix (world → camera, camera looking down −z) of a camera at ``eye``."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = right, true_up, -forward
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def perspective(fov_y, aspect, near, far):
    """The OpenGL projection matrix for a vertical field of view ``fov_y`` (radians)."""
    f = 1.0 / np.tan(fov_y / 2.0)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1, 0]])
