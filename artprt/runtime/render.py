"""The GPU path: skinning and PRT shading in a moderngl vertex shader, for a crowd.

Per frame the CPU computes and uploads only what the vertex shader needs, for every
instance: its joint palette (P matrices) and its block weights W (pose and light folded
into K RGB weights per block, ``Character.evaluate_weights``), both straight from an
:class:`~artprt.runtime.Instances` without reordering. One instanced draw per material
renders every instance: each vertex blends its instance's palette matrices, turns its
normal by the cofactor and sums its row of the vertex basis against its block's
weights, radiance = albedo/π · Σ_k B[v, k] W[b_v, i, k], exactly the CPU
``Character.shade`` (a global basis is one block). The fragment shader multiplies in
the base colour texture. A corner of a flat triangle (``mesh.flat_triangles``: a
NORMAL-less primitive whose vertices are each one triangle's) skins its triangle's
other corners too and takes the posed face's normal, as the CPU's skinning does.

With a capsule prior (``Character.prior``, FORMAT.md §3.8) the CPU also uploads each
instance's posed capsules (``Instances.posed_capsules``, Q × 32 bytes) and its world
light, and the vertex shader adds the prior, occlusion · (A(n) − H(v)) · L, to the
model's radiance before the albedo, from the skinned position and normal, the vertex's
skin joints (it does not see its own bones' capsules) and each vertex's static
occlusion (uploaded once): the formula ``runtime/prior.py`` computes on the CPU.

The same program can shade the skinned normal under each instance's world light without
shadows (``"unshadowed"``, the draw PRT is measured against), or draw an uploaded
per-vertex radiance (``"vertex"``): ground truth, an error map for comparisons, and the
full model's shading, which has no vertex basis to sum.

moderngl is imported here only; on a machine without a GPU, Mesa's llvmpipe runs it
headless through EGL.
"""

import numpy as np

from .prior import FADE
from .sh import basis_factors, clamped_cosine_factors

PRT, UNSHADOWED, VERTEX = "prt", "unshadowed", "vertex"
SOURCES = (PRT, VERTEX, UNSHADOWED)

_VERTEX_SHADER = """
#version 430
in vec3 in_position;
in vec3 in_normal;
in vec2 in_texcoord;
in vec3 in_albedo;  // base colour factor / pi
layout(std430, row_major, binding = 0) readonly buffer Palette { mat4 palette[]; };  // (I, P)
layout(std430, binding = 1) readonly buffer Joints { uint joints[]; };
layout(std430, binding = 2) readonly buffer Weights { float weights[]; };  // skin weights
layout(std430, binding = 3) readonly buffer Basis { vec4 basis[]; };  // (V, K/4): K padded to fours
layout(std430, binding = 4) readonly buffer Light { vec4 light[]; };  // block weights (B, I, 3, K/4)
layout(std430, binding = 8) readonly buffer Values { float values[]; };  // per-vertex values (I, 3, V)
#if FLAT
layout(std430, binding = 9) readonly buffer Flat { ivec4 flat_triangles[]; };  // a corner's triangle and joint
layout(std430, binding = 10) readonly buffer Bind { vec4 bind_positions[]; };
#endif
layout(std430, binding = 5) readonly buffer Blocks { uint blocks[]; };
layout(std430, binding = 6) readonly buffer Sky { float sky[]; };  // world lights (I, n², 3)
#if PRIOR
layout(std430, binding = 11) readonly buffer Capsules { vec4 capsules[]; };  // (I, Q, 2): end a, radius; end b, joint
layout(std430, binding = 12) readonly buffer Occlusion { float occlusion[]; };  // each vertex's static occlusion
#endif
uniform int source;  // 0: basis x block weights (PRT), 1: light holds per-vertex values, 2: unshadowed
uniform bool times_albedo;  // per-vertex values are irradiance / pi (the full model), not radiance
uniform mat4 view_projection;
out vec3 v_position;
out vec3 v_normal;
out vec3 v_radiance;
out vec2 v_texcoord;

const float LOBE[ORDER * ORDER] = float[](LOBE_VALUES);  // [l * ORDER + m]: K_l^m (sqrt 2 for m > 0) A_l
const float BASIS[ORDER * ORDER] = float[](BASIS_VALUES);  // [l * ORDER + m]: K_l^m (sqrt 2 for m > 0)
const float PI = 3.141592653589793;

vec3 sky_light(int k) {
    int at = (gl_InstanceID * ORDER * ORDER + k) * 3;
    return vec3(sky[at], sky[at + 1], sky[at + 2]);
}

vec3 unshadowed(vec3 n) {  // sum_k A_l Y_k(n) L_k by sh.py's recurrence: polynomials in x, y, z
    vec3 sum = vec3(0.0);
    float cos_m = 1.0, sin_m = 0.0, diagonal = 1.0;
    for (int m = 0; m < ORDER; ++m) {
        if (m > 0) {
            float c = n.x * cos_m - n.y * sin_m;
            sin_m = n.x * sin_m + n.y * cos_m;
            cos_m = c;
            diagonal *= float(2 * m - 1);
        }
        float previous = 0.0, q = diagonal;
        for (int l = m; l < ORDER; ++l) {
            if (l == m + 1) {
                previous = q;
                q = float(2 * m + 1) * n.z * q;
            } else if (l > m + 1) {
                float next = (float(2 * l - 1) * n.z * q - float(l + m - 1) * previous) / float(l - m);
                previous = q;
                q = next;
            }
            float w = LOBE[l * ORDER + m] * q;
            int k = l * l + l;
            sum += m == 0 ? w * sky_light(k) : w * (cos_m * sky_light(k + m) + sin_m * sky_light(k - m));
        }
    }
    return sum;
}

// One capsule's part of H(v), the SH of what the capsules hide of a vertex at p with unit
// normal n (FORMAT.md 3.8), added to hidden: F g_l(alpha) Y_lm(u) for the sphere of radius
// r at q, the point of segment ab nearest p; d = |q - p|, u = (q - p) / d, h = d / r,
// k = n.u. F, the sphere's cosine-weighted share of the hemisphere, is max(k, 0) / h^2
// when h^2 k^2 >= 1, else the horizon case; its cap has cos alpha = sqrt(1 - 1/h^2) and
// g_l = (1 + cos alpha) P'_l(cos alpha) / (l (l + 1)), g_0 = 1. Returns F:
// 0 for a capsule p is inside (unseen); FADE > 0 fades F in from h = 1 to 1 + FADE.
float capsule_sh(vec3 p, vec3 n, vec3 a, vec3 b, float r, inout float hidden[ORDER * ORDER]) {
    vec3 axis = b - a;
    float along = clamp(dot(p - a, axis) / max(dot(axis, axis), 1e-12), 0.0, 1.0);
    vec3 to = a + along * axis - p;
    float d = length(to), h = d / r;
    if (!(h > 1.0)) return 0.0;
    vec3 u = to / d;
    float k = dot(n, u), h2 = h * h, k2 = 1.0 - h2 * k * k;
    float f = max(k, 0.0) / h2;
    if (k2 > 0.0) {  // the sphere straddles the horizon
        float root = sqrt(max(h2 - 1.0, 1e-12));
        float across = k * acos(clamp(-k * root / sqrt(max(1.0 - k * k, 1e-12)), -1.0, 1.0));
        f = ((across - sqrt(k2) * root) / h2 + atan(sqrt(k2) / root)) / PI;
    }
    if (FADE > 0.0) f *= clamp((h - 1.0) / FADE, 0.0, 1.0);
    if (f == 0.0) return 0.0;  // wholly below the horizon: it hides nothing
    float c = sqrt(max(1.0 - 1.0 / h2, 0.0));
    float bands[ORDER];  // g_l = (1 + c) P'_l(c) / (l (l + 1)), g_0 = 1: no cancellation for small caps
    float p0 = 1.0, p1 = c, slope = 1.0;  // P_(l-1), P_l and P'_l at cos alpha, from l = 1
    bands[0] = 1.0;
    for (int l = 1; l < ORDER; ++l) {
        bands[l] = (1.0 + c) * slope / float(l * (l + 1));
        float next = (float(2 * l + 1) * c * p1 - float(l) * p0) / float(l + 1);
        slope = float(l + 1) * p1 + c * slope;
        p0 = p1;
        p1 = next;
    }
    float cos_m = 1.0, sin_m = 0.0, diagonal = 1.0;  // Y_lm(u) by unshadowed()'s recurrence
    for (int m = 0; m < ORDER; ++m) {
        if (m > 0) {
            float t = u.x * cos_m - u.y * sin_m;
            sin_m = u.x * sin_m + u.y * cos_m;
            cos_m = t;
            diagonal *= float(2 * m - 1);
        }
        float previous = 0.0, q = diagonal;
        for (int l = m; l < ORDER; ++l) {
            if (l == m + 1) {
                previous = q;
                q = float(2 * m + 1) * u.z * q;
            } else if (l > m + 1) {
                float next = (float(2 * l - 1) * u.z * q - float(l + m - 1) * previous) / float(l - m);
                previous = q;
                q = next;
            }
            float g = bands[l];
            float w = f * g * BASIS[l * ORDER + m] * q;
            int at = l * l + l;
            if (m == 0) hidden[at] += w;
            else {
                hidden[at + m] += w * cos_m;
                hidden[at - m] += w * sin_m;
            }
        }
    }
    return f;
}

#if PRIOR
vec3 prior_light(vec3 p, vec3 n) {  // occlusion (A(n) - H(v)) . L, H's overlaps scaled by s = (1 - prod(1 - F)) / sum F
    float hidden[ORDER * ORDER];
    for (int k = 0; k < ORDER * ORDER; ++k) hidden[k] = 0.0;
    float own[INFLUENCES];  // the joints the vertex is skinned to (weight > 0): their capsules run through its flesh
    for (int i = 0; i < INFLUENCES; ++i) {
        int k = gl_VertexID * INFLUENCES + i;
        own[i] = weights[k] > 0.0 ? float(joints[k]) : -1.0;
    }
    float covered = 0.0, open = 1.0;
    for (int c = 0; c < CAPSULES; ++c) {
        int at = (gl_InstanceID * CAPSULES + c) * 2;
        vec4 a = capsules[at], b = capsules[at + 1];
        bool skinned = false;
        for (int i = 0; i < INFLUENCES; ++i) skinned = skinned || own[i] == b.w;
        if (skinned) continue;
        float f = capsule_sh(p, n, a.xyz, b.xyz, a.w, hidden);
        covered += f;
        open *= 1.0 - f;
    }
    float scale = covered > 0.0 ? PI * (1.0 - open) / covered : 0.0;
    vec3 light = unshadowed(n);
    for (int k = 0; k < ORDER * ORDER; ++k) light -= scale * hidden[k] * sky_light(k);
    return occlusion[gl_VertexID] * light;
}
#endif

mat4 blend(int vertex) {  // the vertex's skin matrix, for this instance
    mat4 m = mat4(0.0);
    for (int i = 0; i < INFLUENCES; ++i) {
        int k = vertex * INFLUENCES + i;
        m += weights[k] * palette[gl_InstanceID * PALETTE + int(joints[k])];
    }
    return m;
}

#if FLAT
vec3 posed(int vertex) {
    return (blend(vertex) * vec4(bind_positions[vertex].xyz, 1.0)).xyz;
}

void flat_normal(inout vec3 normal) {
    // a corner of a flat triangle takes its posed face's normal, turned round under a
    // mirrored joint, as the CPU's skinning does (a triangle without area keeps its own)
    ivec4 corners = flat_triangles[gl_VertexID];  // the triangle's vertices and corner 0's heaviest joint
    if (corners.x < 0) return;
    vec3 first = posed(corners.x);
    vec3 face = cross(posed(corners.y) - first, posed(corners.z) - first);
    if (dot(face, face) == 0.0) return;
    float mirrored = determinant(mat3(palette[gl_InstanceID * PALETTE + corners.w])) < 0.0 ? -1.0 : 1.0;
    normal = mirrored * normalize(face);
}
#endif

void main() {
    mat4 m = blend(gl_VertexID);
    vec4 position = m * vec4(in_position, 1.0);
    mat3 a = mat3(m);
    mat3 cofactor = mat3(cross(a[1], a[2]), cross(a[2], a[0]), cross(a[0], a[1]));
    float handedness = dot(a[0], cross(a[1], a[2])) < 0.0 ? -1.0 : 1.0;
    v_normal = normalize(handedness * (cofactor * in_normal));
#if FLAT
    flat_normal(v_normal);
#endif
    if (source == 0) {  // four components at a time
        int row = gl_VertexID * GROUPS;
        int at = ((int(blocks[gl_VertexID]) * INSTANCES + gl_InstanceID) * 3) * GROUPS;  // W[b, i, 0, 0]
        vec3 irradiance = vec3(0.0);
        for (int g = 0; g < GROUPS; ++g) {
            vec4 b = basis[row + g];
            irradiance += vec3(dot(b, light[at + g]), dot(b, light[at + GROUPS + g]), dot(b, light[at + 2 * GROUPS + g]));
        }
        v_radiance = in_albedo * irradiance;
    } else if (source == 1) {
        int at = gl_InstanceID * 3 * VERTICES + gl_VertexID;
        v_radiance = vec3(values[at], values[at + VERTICES], values[at + 2 * VERTICES]);
        if (times_albedo) v_radiance *= in_albedo;
    } else {
        v_radiance = in_albedo * unshadowed(v_normal);
    }
#if PRIOR
    if (source == 0 || (source == 1 && times_albedo)) v_radiance += in_albedo * prior_light(position.xyz, v_normal);  // the model's part
#endif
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
    """Draws ``instances`` instances of one :class:`~artprt.runtime.Character` with its
    transfer model on the GPU, one instanced draw per material.

    ``textures`` maps a material index to its base colour image ``(H, W, 3|4)`` uint8
    (sRGB, glTF orientation: first row at the top). Each frame: :meth:`show` the instances (or :meth:`set_palette` and one of
    :meth:`set_weights`, with :meth:`set_prior` for a capsule prior,
    :meth:`set_unshadowed`, :meth:`set_vertex_radiance`), then :meth:`render`,
    :meth:`draw` or :meth:`capture`.
    """

    def __init__(self, character, size=(640, 480), ctx=None, textures=None, samples=4, instances=1):
        import moderngl

        self.character, self.size, self.instances = character, tuple(size), int(instances)
        prior = character.prior
        self.capsule_count = 0 if prior is None else prior.capsule_count
        self._own_context = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        mesh, model = character.mesh, character.model
        self.vertex_count, self.influences = mesh.vertex_count, mesh.joints.shape[1]
        rows = None if model is None else model.vertex_rows()
        self.components = 0 if rows is None else rows[0].shape[1]
        self.groups = -(-self.components // 4)  # K in fours: the shader sums vec4s, K padded with zeros
        self.order = character.sh_order
        vertex_shader = _VERTEX_SHADER.replace("#version 430\n", "#version 430\n" + self._defines(mesh))
        self.program = self.ctx.program(vertex_shader=vertex_shader, fragment_shader=_FRAGMENT_SHADER)
        self.capture_program = self.ctx.program(vertex_shader=vertex_shader,
                                                varyings=["v_position", "v_normal", "v_radiance"])
        blocks = 0 if rows is None else model.block_count
        self._weights = np.zeros((blocks, self.instances, 3, 4 * self.groups), np.float32)  # the padded upload
        self._values = np.zeros((self.instances, 3, self.vertex_count), np.float32)
        self._palette = np.empty((self.instances, mesh.palette_size, 4, 4), np.float32)
        self._sky = np.zeros((self.instances, self.order ** 2, 3), np.float32)
        self._capsules = None if prior is None else np.zeros((self.instances, self.capsule_count, 8), np.float32)
        self._storage = self._storage_buffers(mesh, rows, prior)
        self._vertices = self._vertex_buffer(character)
        self._draws = self._material_draws(character, textures or {})
        self.source, self._times_albedo = PRT, False
        self._capture = self.ctx.buffer(reserve=self.instances * self.vertex_count * 9 * 4)
        self._capture_vao = self.ctx.vertex_array(self.capture_program, self._attributes(self.capture_program))
        self._framebuffers(samples)
        self.exposure = 1.0
        self.view_projection = np.eye(4)
        self._moderngl = moderngl

    def _defines(self, mesh):
        lobe, basis = (", ".join(f"{value:.9e}" for value in factors(self.order).ravel())
                       for factors in (clamped_cosine_factors, basis_factors))
        return "".join(f"#define {name} {value}\n" for name, value in (
            ("INFLUENCES", self.influences), ("GROUPS", max(self.groups, 1)), ("ORDER", self.order),
            ("PALETTE", mesh.palette_size), ("INSTANCES", self.instances), ("VERTICES", self.vertex_count),
            ("FLAT", int(len(mesh.flat_triangles) > 0)), ("LOBE_VALUES", lobe), ("BASIS_VALUES", basis),
            ("PRIOR", int(self.character.prior is not None)), ("CAPSULES", self.capsule_count), ("FADE", f"{FADE:.9e}")))

    def _storage_buffers(self, mesh, rows, prior):
        basis, blocks = ((np.zeros((1, 4), np.float32), np.zeros(1, np.uint32)) if rows is None else rows)
        padded = np.zeros((len(basis), 4 * max(self.groups, 1)), np.float32)
        padded[:, :basis.shape[1]] = basis
        return {
            0: self.ctx.buffer(reserve=self._palette.nbytes),
            1: self.ctx.buffer(np.ascontiguousarray(mesh.joints, dtype=np.uint32).tobytes()),
            2: self.ctx.buffer(np.ascontiguousarray(mesh.weights, dtype=np.float32).tobytes()),
            3: self.ctx.buffer(padded.tobytes()),
            4: self.ctx.buffer(reserve=max(self._weights.nbytes, 16)),
            5: self.ctx.buffer(np.ascontiguousarray(blocks, dtype=np.uint32).tobytes()),
            6: self.ctx.buffer(reserve=self._sky.nbytes),
            8: self.ctx.buffer(reserve=self._values.nbytes),
            9: self.ctx.buffer(flat_corners(mesh).tobytes()),
            10: self.ctx.buffer(np.c_[mesh.positions, np.ones(mesh.vertex_count)].astype(np.float32).tobytes()),
            **({} if prior is None else {
                11: self.ctx.buffer(reserve=max(self._capsules.nbytes, 32)),
                12: self.ctx.buffer(np.ascontiguousarray(prior.occlusion, dtype=np.float32).tobytes())}),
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
        self._targets = [self.framebuffer, self._color, self._depth]  # what release frees
        if samples > 1:
            color = self.ctx.renderbuffer(self.size, 4, samples=samples)
            depth = self.ctx.depth_renderbuffer(self.size, samples=samples)
            self._msaa = self.ctx.framebuffer([color], depth)
            self._targets += [self._msaa, color, depth]
        else:
            self._msaa = self.framebuffer

    # per frame -------------------------------------------------------------------------

    def show(self, instances):
        """Upload the palette and block weights of :class:`Instances` (after
        ``Character.evaluate_weights``), and with a capsule prior the posed capsules and
        world lights: PRT shading of every instance."""
        self.set_palette(instances.palette)
        self.set_weights(instances.weights)
        if instances.posed_capsules is not None:
            self.set_prior(instances.posed_capsules.packed, instances.world_lights)

    def set_prior(self, capsules, world_lights):
        """The capsule prior's per-frame inputs: every instance's posed capsules ``(I, Q, 8)``
        (``instances.posed_capsules.packed``) and world light ``(I, n², 3)``, which PRT
        shading adds the prior under (with :meth:`set_weights`)."""
        if self._capsules is None:
            raise ValueError(f"{self.character.name} has no capsule prior: set_prior has nothing to shade")
        if np.shape(capsules) != self._capsules.shape:
            raise ValueError(f"the renderer takes posed capsules of shape {self._capsules.shape}, got {np.shape(capsules)}")
        np.copyto(self._capsules, capsules)
        self._storage[11].write(self._capsules)
        self._write_sky(world_lights)

    def set_palette(self, palette):
        """Upload the joint matrices ``(I, P, 4, 4)`` of every instance (``instances.palette``)."""
        if np.shape(palette) != self._palette.shape:
            raise ValueError(f"the renderer takes palettes of shape {self._palette.shape}, got {np.shape(palette)}")
        np.copyto(self._palette, palette)
        self._storage[0].write(self._palette)

    def set_weights(self, weights):
        """PRT shading from the block weights ``(B, I, 3, K)`` (``instances.weights``),
        uploaded as they are; the full model's are per vertex already."""
        model = self.character.model
        expected = (model.block_count, self.instances, 3, model.vertex_components)
        if np.shape(weights) != expected:
            raise ValueError(f"the renderer takes block weights of shape {expected}, got {np.shape(weights)}")
        if self.components == 0:  # the full model: per-vertex irradiance / π, (1, I, 3, V)
            self._write_values(weights[0])
            self.source, self._times_albedo = VERTEX, True
            return
        if self.components == self._weights.shape[3]:  # K in whole fours: as they lie in memory
            self._storage[4].write(np.ascontiguousarray(weights, dtype=np.float32))
        else:
            self._weights[..., :self.components] = weights
            self._storage[4].write(self._weights)
        self.source, self._times_albedo = PRT, False

    def set_unshadowed(self, world_lights):
        """Shade each instance's skinned normal under its world light ``(I, n², 3)``
        (``instances.world_lights``), unshadowed: the draw that PRT replaces."""
        self._write_sky(world_lights)
        self.source = UNSHADOWED

    def _write_sky(self, world_lights):
        self._check_instances(len(world_lights), "world lights")
        count = min(world_lights.shape[1], self._sky.shape[1])
        self._sky[:, :count] = world_lights[:, :count]
        self._sky[:, count:] = 0.0
        self._storage[6].write(self._sky)

    def set_vertex_radiance(self, radiance):
        """Draw this per-vertex radiance ``(V, 3)`` (every instance) or ``(I, V, 3)``
        instead (ground truth, unshadowed, a map)."""
        self._write_values(np.swapaxes(np.asarray(radiance), -1, -2))
        self.source, self._times_albedo = VERTEX, False

    def _write_values(self, planes):
        """Per-vertex values as channel planes ``(I | 1, 3, V)`` into their buffer."""
        self._values[...] = planes
        self._storage[8].write(self._values)

    def _check_instances(self, count, what):
        if count != self.instances:
            raise ValueError(f"the renderer draws {self.instances} instances, got {what} for {count}")

    def _bind(self, program):
        for binding, buffer in self._storage.items():
            buffer.bind_to_storage_buffer(binding)
        program["source"] = SOURCES.index(self.source)
        if "times_albedo" in program:
            program["times_albedo"] = self._times_albedo
        program["view_projection"].write(self.view_projection.T.astype(np.float32).tobytes())

    def render(self, view_projection, background=(0.08, 0.08, 0.1), textured=True):
        """:meth:`draw`, then :meth:`read`: the frame as an ``(H, W, 3)`` uint8 sRGB image
        (``textured=False`` leaves the base colour textures out, as for an error map).
        Reading back waits for the GPU: per frame, call :meth:`draw` instead."""
        self.draw(view_projection, background, textured)
        return self.read()

    def read(self):
        """The last :meth:`draw` as an ``(H, W, 3)`` uint8 sRGB image, first row at the top
        (read back from :attr:`framebuffer`: only when it is wanted)."""
        pixels = np.frombuffer(self.framebuffer.read(components=3), np.uint8)
        return pixels.reshape(self.size[1], self.size[0], 3)[::-1]

    def draw(self, view_projection, background=(0.08, 0.08, 0.1), textured=True):
        """Draw every instance into :attr:`framebuffer`, one instanced draw per
        material; read nothing back (a window blits it)."""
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
            self.vao.render(self._moderngl.TRIANGLES, vertices=count, first=first, instances=self.instances)
        if self._msaa is not self.framebuffer:
            self.ctx.copy_framebuffer(self.framebuffer, self._msaa)

    def capture(self):
        """Every instance's per-vertex ``(positions, normals, radiance)`` ``(I, V, 3)``
        float32 as the vertex shader computes them (transform feedback): what tests
        compare with the CPU."""
        self.framebuffer.use()  # a draw needs a complete framebuffer, even with nothing drawn
        self._bind(self.capture_program)
        self._capture_vao.transform(self._capture, self._moderngl.POINTS, vertices=self.vertex_count,
                                    instances=self.instances)
        data = np.frombuffer(self._capture.read(), np.float32).reshape(self.instances, self.vertex_count, 3, 3)
        return data[:, :, 0].copy(), data[:, :, 1].copy(), data[:, :, 2].copy()

    def release(self):
        """Free the GL objects (and the context, when the renderer made it)."""
        if self._own_context:
            self.ctx.release()
            return
        textures = [texture for _, _, texture in self._draws if texture is not None]
        for resource in (*self._storage.values(), self._vertices, self._indices, self._capture, self.vao,
                         self._capture_vao, self.program, self.capture_program, *textures, *self._targets):
            resource.release()


def flat_corners(mesh):
    """Per vertex ``(V, 4)`` int32: the corners of the flat triangle it is a corner of, in
    the triangle's order, and the heaviest joint of the first (−1 where it is no flat
    triangle's corner): what the vertex shader needs to give it the posed face's normal."""
    table = np.full((mesh.vertex_count, 4), -1, np.int32)
    triangles = mesh.triangles[mesh.flat_triangles]
    heaviest = mesh.joints[triangles[:, 0], np.argmax(mesh.weights[triangles[:, 0]], axis=1)]
    table[triangles.reshape(-1)] = np.repeat(np.c_[triangles, heaviest], 3, axis=0)
    return table


def look_at(eye, target, up=(0.0, 1.0, 0.0)):
    """The view matrix (world → camera, camera looking down −z) of a camera at ``eye``:
    4×4 for column vectors (``view @ [x, y, z, 1]``), as numpy holds it; ``draw``
    takes ``perspective(…) @ look_at(…)`` and uploads it transposed, as GLSL wants."""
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
    """The OpenGL projection matrix (clip z from −w at ``near`` to w at ``far``, column
    vectors) for a vertical field of view ``fov_y`` in radians."""
    f = 1.0 / np.tan(fov_y / 2.0)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1, 0]])
