"""KHR_texture_transform on base colour textures: the importer hands the renderer the
coordinates each vertex's base colour texture samples with (the set the material names,
transformed), so a transformed texture renders as pre-transformed coordinates do."""

import base64
import io
import json

import numpy as np
import pytest

from artprt.exporter import GltfError, load_character
from artprt.exporter.asset_content import write_character_asset
from artprt.exporter.gltf_import import texture_transform_matrix
from artprt.exporter.textures import base_color_images

# A quad filling clip space (x right, y up, z = 0), its first vertex at the top left.
QUAD = np.array([[-1, 1, 0], [1, 1, 0], [-1, -1, 0], [1, -1, 0]], dtype=np.float32)
QUAD_NORMALS = np.tile(np.float32([0, 0, 1]), (4, 1))
QUAD_TRIANGLES = np.array([0, 2, 1, 1, 2, 3], dtype=np.uint16)
UV = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=np.float32)  # glTF: v down, so the image upright
OTHER_UV = np.array([[0.1, 0.2], [0.9, 0.3], [0.2, 0.7], [0.8, 0.95]], dtype=np.float32)
EXAMPLE = {"offset": [0, 1], "rotation": np.pi / 2, "scale": [0.5, 0.5]}  # the extension's README example
TRANSFORM = {"offset": [0.3, -1.2], "rotation": 0.7, "scale": [1.5, -0.6]}
COMPONENT_TYPES = {np.dtype(np.float32): 5126, np.dtype(np.uint16): 5123}


def spec_transform(uv, offset=(0.0, 0.0), rotation=0.0, scale=(1.0, 1.0)):
    """The extension's matrices multiplied out, translation · rotation · scale on
    (u, v, 1), the rotation counter-clockwise in UV space (v down)."""
    c, s = np.cos(rotation), np.sin(rotation)
    translation = np.array([[1, 0, offset[0]], [0, 1, offset[1]], [0, 0, 1]])
    turn = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    scaling = np.diag([scale[0], scale[1], 1.0])
    return (np.c_[uv, np.ones(len(uv))] @ (translation @ turn @ scaling).T)[:, :2]


def png_bytes(pixels):
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(pixels).save(out, "PNG")
    return out.getvalue()


def quadrant_image():
    """8 × 8 texels: the lower-left quadrant holds four 2 × 2 blocks (red, green above;
    blue, white below), the rest grey."""
    image = np.full((8, 8, 3), 128, np.uint8)
    for (row, column), colour in zip([(4, 0), (4, 2), (6, 0), (6, 2)],
                                     [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)]):
        image[row:row + 2, column:column + 2] = colour
    return image


def quad_gltf(image, texcoords=(UV,), texture_info=None, attributes=None):
    """A textured quad (one primitive, one material) as a .gltf document; ``texcoords``
    become TEXCOORD_0, TEXCOORD_1, ...; ``texture_info`` is merged into the material's
    baseColorTexture (None: a material without a texture)."""
    arrays = [QUAD, QUAD_NORMALS, QUAD_TRIANGLES, *texcoords]
    blob, views = b"", []
    for array in arrays:
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes})
        blob += array.tobytes() + bytes(-array.nbytes % 4)
    accessors = [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
                  "min": [-1, -1, 0], "max": [1, 1, 0]},
                 {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
                 {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}]
    accessors += [{"bufferView": 3 + k, "componentType": COMPONENT_TYPES[t.dtype], "count": 4, "type": "VEC2"}
                  for k, t in enumerate(texcoords)]
    primitive_attributes = {"POSITION": 0, "NORMAL": 1, **{f"TEXCOORD_{k}": 3 + k for k in range(len(texcoords))}}
    pbr = {} if texture_info is None else {"baseColorTexture": {"index": 0, **texture_info}}
    return {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}],
        "bufferViews": views, "accessors": accessors,
        "images": [{"uri": "data:image/png;base64," + base64.b64encode(png_bytes(image)).decode()}],
        "textures": [{"source": 0}],
        "materials": [{"pbrMetallicRoughness": pbr}],
        "meshes": [{"primitives": [{"attributes": {**primitive_attributes, **(attributes or {})},
                                    "indices": 2, "material": 0}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0,
    }


def with_transform(transform):
    return {"extensions": {"KHR_texture_transform": transform}}


def save(tmp_path, gltf, name="quad.gltf"):
    path = tmp_path / name
    path.write_text(json.dumps(gltf))
    return path


def imported(tmp_path, gltf):
    return load_character(save(tmp_path, gltf)).texcoords


# -- the transform ----------------------------------------------------------------------------


def test_the_extensions_example_picks_the_lower_left_quadrant_turned_clockwise():
    """The README's example: offset (0, 1), rotation π/2, scale 0.5 "utilizes only the
    lower left quadrant of the source image, rotated clockwise 90°". The image's top
    left corner (UV (0, 0)) samples the quadrant's bottom left, its top right the
    quadrant's top left: the quadrant turned clockwise."""
    matrix = texture_transform_matrix(EXAMPLE["offset"], EXAMPLE["rotation"], EXAMPLE["scale"])
    corners = UV @ matrix[:, :2].T + matrix[:, 2]
    np.testing.assert_allclose(corners, [[0, 1], [0, 0.5], [0.5, 1], [0.5, 0.5]], atol=1e-12)


def test_the_extensions_bottom_left_origin_example_flips_v():
    matrix = texture_transform_matrix([0, 1], 0.0, [1, -1])
    np.testing.assert_allclose(OTHER_UV @ matrix[:, :2].T + matrix[:, 2], np.c_[OTHER_UV[:, 0], 1 - OTHER_UV[:, 1]])


@pytest.mark.parametrize("transform", [{}, {"offset": [0.25, -2.0]}, {"rotation": 1.1}, {"scale": [2.0, 0.5]},
                                       TRANSFORM])
def test_imported_texcoords_are_the_spec_transform_of_the_set(tmp_path, transform):
    texcoords = imported(tmp_path, quad_gltf(quadrant_image(), (OTHER_UV,), with_transform(transform)))
    assert texcoords.dtype == np.float32
    np.testing.assert_allclose(texcoords, spec_transform(OTHER_UV, **transform), atol=1e-6)


@pytest.mark.parametrize("info, expected", [
    ({}, 0),
    ({"texCoord": 1}, 1),
    (with_transform({"texCoord": 1}), 1),
    ({"texCoord": 1, **with_transform({"texCoord": 0})}, 0),  # the extension's texCoord overrides
    ({"texCoord": 1, **with_transform({})}, 1),  # and without one the textureInfo's stands
])
def test_the_set_is_the_one_the_texture_info_names_and_the_extension_overrides(tmp_path, info, expected):
    transform = info.get("extensions", {}).get("KHR_texture_transform", {})
    texcoords = imported(tmp_path, quad_gltf(quadrant_image(), (UV, OTHER_UV), info))
    source = (UV, OTHER_UV)[expected]
    np.testing.assert_allclose(texcoords, spec_transform(source, **{k: v for k, v in transform.items()
                                                                    if k != "texCoord"}), atol=1e-6)


def test_a_transformed_override_of_the_set(tmp_path):
    info = {"texCoord": 0, **with_transform({**TRANSFORM, "texCoord": 1})}
    texcoords = imported(tmp_path, quad_gltf(quadrant_image(), (UV, OTHER_UV), info))
    np.testing.assert_allclose(texcoords, spec_transform(OTHER_UV, **TRANSFORM), atol=1e-6)


def test_quantized_texcoords_are_mapped_to_floats_by_the_transform(tmp_path):
    """As KHR_mesh_quantization stores them (gltfpack's way): integers, with the
    dequantizing scale and offset in KHR_texture_transform."""
    stored = np.round(OTHER_UV * 4000).astype(np.uint16)
    transform = {"offset": [0.5, 0.25], "scale": [1 / 4000, 1 / 4000]}
    texcoords = imported(tmp_path, quad_gltf(quadrant_image(), (stored,), with_transform(transform)))
    np.testing.assert_allclose(texcoords, OTHER_UV + [0.5, 0.25], atol=1e-6)


def test_a_material_without_a_base_colour_texture_keeps_texcoord_0(tmp_path):
    gltf = quad_gltf(quadrant_image(), (UV, OTHER_UV), None)
    np.testing.assert_array_equal(imported(tmp_path, gltf), UV)


def test_a_missing_set_is_a_warning_and_zeros(tmp_path):
    character = load_character(save(tmp_path, quad_gltf(quadrant_image(), (UV,), with_transform({"texCoord": 2}))))
    assert character.texcoords is None
    assert character.warnings == [
        "meshes[0].primitives[0].attributes: no TEXCOORD_2, which materials[0].pbrMetallicRoughness."
        "baseColorTexture.extensions.KHR_texture_transform samples with; its texture coordinates are zero"]


def test_the_extension_is_supported_when_used_and_when_required(tmp_path):
    gltf = quad_gltf(quadrant_image(), (UV,), with_transform(TRANSFORM))
    gltf["extensionsUsed"] = gltf["extensionsRequired"] = ["KHR_texture_transform"]
    assert load_character(save(tmp_path, gltf)).warnings == []


@pytest.mark.parametrize("transform, message", [
    ({"rotation": "0.5"}, r"KHR_texture_transform\.rotation: must be a number, got '0\.5'"),
    ({"rotation": True}, r"KHR_texture_transform\.rotation: must be a number, got True"),
    ({"rotation": 10 ** 400}, r"KHR_texture_transform\.rotation: must be finite"),
    ({"offset": [1]}, r"KHR_texture_transform\.offset: must be an array of 2 numbers"),
    ({"scale": [1, "2"]}, r"KHR_texture_transform\.scale: must be an array of 2 numbers"),
    ({"texCoord": -1}, r"KHR_texture_transform\.texCoord: must be an integer >= 0, got -1"),
    ({"scale": [1e300, 1]}, r"KHR_texture_transform\.scale: holds 1e\+300, past float32 range"),
    ({"scale": [3e38, 1], "offset": [3e38, 0]}, r"KHR_texture_transform: maps meshes\[0\]\.primitives\[0\]\.attributes\.TEXCOORD_0 "
                            r"past float32 range"),
    ([1, 2], r"baseColorTexture\.extensions\.KHR_texture_transform: must be an object"),
])
def test_a_malformed_transform_is_named(tmp_path, transform, message):
    with pytest.raises(GltfError, match=message):
        load_character(save(tmp_path, quad_gltf(quadrant_image(), (OTHER_UV,), with_transform(transform))))


def test_a_malformed_texcoord_is_named(tmp_path):
    with pytest.raises(GltfError, match=r"baseColorTexture\.texCoord: must be an integer >= 0, got 'a'"):
        load_character(save(tmp_path, quad_gltf(quadrant_image(), (UV,), {"texCoord": "a"})))


# -- the pipeline renders it --------------------------------------------------------------------


@pytest.fixture(scope="module")
def context():
    """One headless GL context for the module's renders (skipped where there is none)."""
    pytest.importorskip("moderngl")
    from artprt.runtime.render import create_context

    try:
        ctx = create_context()
    except Exception as exc:  # noqa: BLE001 - no GL 4.3 here
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    yield ctx
    ctx.release()


def rendered(tmp_path, context, gltf, size=(64, 64)):
    """The quad exported to a .prt, loaded by the runtime and drawn filling the frame under
    unit radiance, with the base colour textures the glTF's materials give."""
    from artprt.runtime import Character
    from artprt.runtime.render import Renderer

    source = save(tmp_path, gltf)
    asset = tmp_path / "quad.prt"
    write_character_asset(load_character(source), asset)
    character = Character.load(asset)
    renderer = Renderer(character, size, ctx=context, textures=base_color_images(source), samples=1)
    try:
        renderer.set_palette(np.broadcast_to(np.eye(4), (1, character.mesh.palette_size, 4, 4)))
        renderer.set_vertex_radiance(np.ones((character.mesh.vertex_count, 3)))
        return renderer.render(np.eye(4), background=(0.0, 0.0, 0.0)).astype(np.int16)
    finally:
        renderer.release()


def test_a_transformed_texture_renders_as_pre_transformed_texcoords(tmp_path, context):
    image = np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    transformed = rendered(tmp_path, context, quad_gltf(image, (OTHER_UV,), with_transform(TRANSFORM)))
    baked = spec_transform(OTHER_UV, **TRANSFORM).astype(np.float32)
    plain = rendered(tmp_path, context, quad_gltf(image, (baked,), {}))
    assert np.abs(transformed - plain).max() <= 1
    assert transformed.std() > 20  # the texture is there, not a flat colour


def test_the_extensions_example_renders_the_lower_left_quadrant_turned_clockwise(tmp_path, context):
    """The whole pipeline against the README's words: the quadrant (red, green above;
    blue, white below) turned clockwise shows blue at the top left, red at the top right,
    green at the bottom right and white at the bottom left (sampled at each screen
    quadrant's middle, away from filtered edges)."""
    frame = rendered(tmp_path, context, quad_gltf(quadrant_image(), (UV,), with_transform(EXAMPLE)))
    middles = {name: frame[row, column] for name, (row, column) in
               {"top left": (16, 16), "top right": (16, 48), "bottom left": (48, 16), "bottom right": (48, 48)}.items()}
    expected = {"top left": (0, 0, 255), "top right": (255, 0, 0), "bottom left": (255, 255, 255),
                "bottom right": (0, 255, 0)}
    for name, colour in expected.items():
        assert np.abs(middles[name] - colour).max() <= 2, (name, middles[name])


def test_whole_offsets_wrap_to_the_same_image(tmp_path, context):
    """Textures repeat (glTF's default wrap), so an offset of whole textures, which moves
    every coordinate outside [0, 1], changes nothing."""
    image = np.random.default_rng(1).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    plain = rendered(tmp_path, context, quad_gltf(image, (OTHER_UV,), {}))
    moved = rendered(tmp_path, context, quad_gltf(image, (OTHER_UV,), with_transform({"offset": [2.0, -3.0]})))
    assert np.abs(moved - plain).max() <= 1
