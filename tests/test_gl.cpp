// tests/test_gl.cpp - the GL context interface and the GL passes.
#include <catch2/catch.hpp>

#include <vector>

#include "gl/gl.hpp"
#include "radiosity.hpp"

using namespace radiosity;

TEST_CASE("both GL backends create a 4.5 core context and render a known triangle", "[gl]") {
  for (gl::Backend backend : {gl::Backend::kOsmesa, gl::Backend::kEgl}) {
    CAPTURE(gl::backend_name(backend));
    auto ctx = gl::create_context(backend);
    const gl::Api& g = ctx->api();
    GLint major = 0, minor = 0;
    g.GetIntegerv(GL_MAJOR_VERSION, &major);
    g.GetIntegerv(GL_MINOR_VERSION, &minor);
    CAPTURE(ctx->renderer());
    CHECK(major * 10 + minor >= 45);
    // A triangle covering the lower-left half of a 16 x 16 target, in red, on blue.
    const char* vs = "#version 450 core\nconst vec2 p[3] = vec2[](vec2(-1,-1), vec2(1,-1), vec2(-1,1));\n"
                     "void main() { gl_Position = vec4(p[gl_VertexID], 0, 1); }\n";
    const char* fs = "#version 450 core\nout vec4 color;\nvoid main() { color = vec4(1, 0, 0, 1); }\n";
    GLuint program = gl::build_program(g, vs, fs);
    GLuint tex = 0, fbo = 0, vao = 0;
    g.GenTextures(1, &tex);
    g.BindTexture(GL_TEXTURE_2D, tex);
    g.TexImage2D(GL_TEXTURE_2D, 0, GL_RGBA8, 16, 16, 0, GL_RGBA, GL_UNSIGNED_BYTE, nullptr);
    g.GenFramebuffers(1, &fbo);
    g.BindFramebuffer(GL_FRAMEBUFFER, fbo);
    g.FramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, tex, 0);
    REQUIRE(g.CheckFramebufferStatus(GL_FRAMEBUFFER) == GL_FRAMEBUFFER_COMPLETE);
    g.GenVertexArrays(1, &vao);
    g.BindVertexArray(vao);
    g.Viewport(0, 0, 16, 16);
    g.ClearColor(0, 0, 1, 1);
    g.Clear(GL_COLOR_BUFFER_BIT);
    g.UseProgram(program);
    g.DrawArrays(GL_TRIANGLES, 0, 3);
    std::vector<uint8_t> px(16 * 16 * 4);
    g.ReadPixels(0, 0, 16, 16, GL_RGBA, GL_UNSIGNED_BYTE, px.data());
    gl::check(g, "triangle test");
    auto at = [&](int x, int y) { return &px[size_t(4 * (y * 16 + x))]; };
    CHECK(int(at(2, 2)[0]) == 255);   // inside: red
    CHECK(int(at(2, 2)[2]) == 0);
    CHECK(int(at(13, 13)[0]) == 0);   // outside: blue
    CHECK(int(at(13, 13)[2]) == 255);
    g.DeleteVertexArrays(1, &vao);
    g.DeleteFramebuffers(1, &fbo);
    g.DeleteTextures(1, &tex);
    g.DeleteProgram(program);
  }
}

// ---- the GL passes ----

#include "fixtures.hpp"
#include "stages/frame.hpp"
#include "gl/passes.hpp"
#include "scenes.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "stages/receivers.hpp"
#include "stages/final_image.hpp"
#include "stages/transport.hpp"
#include "methods/pathtrace.hpp"
#include "methods/metrics.hpp"
#include "stages/bc1.hpp"

namespace {

Precomputed precomputed_from(const test::Precompute& p, const CompressOptions& o = {}) {
  Precomputed d;
  d.patches = p.patches;
  d.transport = compress(p.t, p.patches, o);
  d.emitter_irradiance = p.emitters;
  d.sky_visibility = p.f.sky;
  return d;
}

double relative_l2(const std::vector<glm::vec3>& a, const std::vector<glm::vec3>& b) {
  double num = 0.0, den = 0.0;
  for (size_t i = 0; i < a.size(); ++i) {
    const glm::dvec3 d = glm::dvec3(a[i]) - glm::dvec3(b[i]);
    num += glm::dot(d, d);
    den += glm::dot(glm::dvec3(b[i]), glm::dvec3(b[i]));
  }
  return std::sqrt(num / den);
}

}  // namespace

TEST_CASE("the CPU BC1 decoder matches the texture the GL path samples, texel by texel", "[gl]") {
  const test::Precompute& p = test::cornell_precompute(300);
  const Precomputed d = precomputed_from(p);
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, p.scene, d);
  const std::vector<uint8_t> texels = rt.decoded_texels();
  const uint32_t size = d.transport.padded, nb = size / 4;
  size_t mismatches = 0;
  for (uint32_t by = 0; by < nb; ++by)
    for (uint32_t bx = 0; bx < nb; ++bx) {
      uint8_t dec[16][3];
      bc1_decode(d.transport.blocks[size_t(by) * nb + bx], dec);
      for (int k = 0; k < 16; ++k)
        for (int c = 0; c < 3; ++c)
          mismatches += texels[3 * ((size_t(4 * by + k / 4)) * size + 4 * bx + k % 4) + c] != dec[k][c];
    }
  CHECK(mismatches == 0);
}

TEST_CASE("GL and CPU products with the compressed matrix agree within 1e-3", "[gl]") {
  const test::Precompute& p = test::cornell_precompute(300);
  const Precomputed d = precomputed_from(p);
  for (gl::Backend backend : {gl::Backend::kOsmesa, gl::Backend::kEgl}) {
    auto ctx = gl::create_context(backend);
    gl::Runtime rt(*ctx, p.scene, d);
    std::vector<glm::vec3> cpu(d.transport.n);
    multiply(d.transport, p.emitters, cpu);
    const std::vector<glm::vec3> gpu = rt.multiply(p.emitters);
    CAPTURE(gl::backend_name(backend));
    CHECK(relative_l2(gpu, cpu) < 1e-3);
  }
}

TEST_CASE("a matrix wider than the GL's texture limit stays on the CPU: the GL product refuses naming the limit, the other passes run", "[gl]") {
  // gl/passes.cpp: the BC1 texture of S is padded x padded texels; wider than the limit
  // (GL_MAX_TEXTURE_SIZE, or the Runtime's max_texture below it) it is not uploaded, multiply()
  // throws naming the limit (the CPU product, --matvec cpu, is the way) and the direct light and
  // classical passes, which do not read the texture, give what they give with the matrix uploaded.
  const test::Precompute& p = test::cornell_precompute(300);
  const Precomputed d = precomputed_from(p);
  const uint32_t side = d.transport.padded;
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime full(*ctx, p.scene, d), at_limit(*ctx, p.scene, d, 512, side), below(*ctx, p.scene, d, 512, side - 4);
  CAPTURE(side);
  // At the limit the texture fits (the test is padded > limit): the same product.
  CHECK(at_limit.multiply(p.emitters) == full.multiply(p.emitters));
  CHECK_THROWS_WITH(below.multiply(p.emitters), Catch::Contains("largest texture (" + std::to_string(side - 4) + " texels)") &&
                                                    Catch::Contains("--matvec cpu"));
  Light l;
  l.type = Light::Type::kPoint;
  l.position = {0.0f, 1.5f, 0.0f};
  l.intensity = glm::vec3(1.0f);
  full.set_lights(std::span<const Light>(&l, 1));
  below.set_lights(std::span<const Light>(&l, 1));
  CHECK(below.direct_light() == full.direct_light());
  CHECK(below.classic_bounces(p.f, p.emitters, 2) == full.classic_bounces(p.f, p.emitters, 2));
}

TEST_CASE("classical bounces in the GL pass equal the CPU ones", "[gl]") {
  const test::Precompute& p = test::cornell_precompute(300);
  const Precomputed d = precomputed_from(p);
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, p.scene, d);
  for (uint32_t k : {1u, 4u, 8u}) {
    const std::vector<glm::vec3> cpu = classic_bounces(p.f, p.patches, p.emitters, k), gpu = rt.classic_bounces(p.f, p.emitters, k);
    CAPTURE(k);
    CHECK(relative_l2(gpu, cpu) < 1e-5);
  }
}

TEST_CASE("a point behind an occluder gets no direct light and one in view gets the point-light value", "[gl]") {
  // A 2 x 2 floor, a point light 1 above its centre, and a plate at height 0.5 over the corner x, y > 0.3.
  Scene s;
  const uint32_t m = test::add_material(s, glm::vec3(0.5f));
  add_quad(s, {-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}, m);
  add_quad(s, {0.3f, 0.3f, 0.5f}, {0.3f, 1.2f, 0.5f}, {1.2f, 1.2f, 0.5f}, {1.2f, 0.3f, 0.5f}, m);  // faces down
  s = test::finished(s);
  Light l;
  l.position = {0, 0, 1};
  l.intensity = glm::vec3(2.0f);
  const test::DirectLight d = test::direct_light_cpu_and_gl(s, l, 300);
  const std::vector<glm::vec3>& cpu = d.cpu;
  const std::vector<glm::vec3>& gpu = d.gpu;
  const uint32_t n = uint32_t(d.patches.size());
  int lit = 0, dark = 0;
  for (uint32_t i = 0; i < n; ++i) {
    const glm::vec3 c = d.patches.center[i];
    if (d.patches.normal[i].z < 0.99f || c.z > 0.1f) continue;  // floor patches only
    // The analytic value: mean of I cos / d^2 over the patch's sample points.
    double analytic = 0.0;
    for (uint32_t q = d.patches.sample_begin[i]; q < d.patches.sample_begin[i + 1]; ++q) {
      const glm::vec3 to = l.position - d.patches.sample_point[q];
      analytic += 2.0 * to.z / std::pow(glm::length(to), 3.0);
    }
    analytic /= d.patches.sample_begin[i + 1] - d.patches.sample_begin[i];
    // The plate's shadow on the floor: x, y in (0.6, 2.4) (projected from height 0.5 of a light at 1).
    const bool shadowed = c.x > 0.6f + 0.1f && c.y > 0.6f + 0.1f;
    const bool open = c.x < 0.6f - 0.15f || c.y < 0.6f - 0.15f;
    CAPTURE(i, c.x, c.y, cpu[i].g, gpu[i].g, analytic);
    if (shadowed) {
      CHECK(cpu[i].g == 0.0f);
      CHECK(gpu[i].g < 1e-3f);
      ++dark;
    } else if (open) {
      CHECK(cpu[i].g == Approx(analytic).epsilon(1e-4));
      CHECK(gpu[i].g == Approx(analytic).epsilon(0.01));
      ++lit;
    }
  }
  CHECK(lit > 50);
  CHECK(dark > 5);
}

TEST_CASE("furnace: a camera inside a closed box of albedo rho and emission Ke sees Ke / (1 - rho)", "[gl]") {
  const float rho = 0.8f, ke = 0.5f;
  Scene s;
  add_box(s, {0, 0, 0}, {1, 1, 1}, test::add_material(s, glm::vec3(rho), glm::vec3(ke)), /*inward=*/true);
  s = test::finished(s);
  SimplifyOptions so;
  so.patch_budget = 150;
  Precomputed d;
  d.patches = simplify(s, so);
  RayScene rays(s);
  FormFactorOptions fo;
  fo.rays_per_patch = 4096;
  const FormFactors f = form_factors(d.patches, rays, fo);
  d.transport = compress(transport(f, d.patches, {}), d.patches, {});
  d.emitter_irradiance = direct_from_emitters(f, d.patches);
  d.sky_visibility = f.sky;
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  Camera cam;
  cam.eye = {0.5f, 0.5f, 0.5f};
  cam.target = {0.1f, 0.3f, 0.05f};
  cam.yfov = glm::radians(100.0f);
  const float expected = ke / (1.0f - rho);
  // Both transfers, both final images (GL and CPU), the GL product: every pixel within 2%.
  for (TransferKind kind : {TransferKind::kPatches, TransferKind::kGather}) {
    TransferOptions to;
    to.kind = kind;
    d.receivers = make_receivers(s, d.patches, rays, d.emitter_irradiance, d.sky_visibility, to);
    for (FrameSettings::Where where : {FrameSettings::Where::kGl, FrameSettings::Where::kCpu}) {
      FrameSettings fs;
      fs.image = fs.direct = where;
      FrameRenderer fr(s, d, ctx.get(), rays, fs);
      const Frame frame = fr.render({}, cam, 64, 64, fr.compressed_gl());
      double worst = 0.0;
      for (float v : frame.image.rgb) worst = std::max(worst, std::abs(double(v) / expected - 1.0));
      CAPTURE(transfer_kind_name(kind), fr.image_on_cpu(), worst);
      CHECK(worst < 0.02);
    }
  }
}

namespace {
// The mean of one channel of a linear RGB image.
double mean_channel(const std::vector<float>& rgb, int channel) {
  double sum = 0.0;
  for (size_t k = size_t(channel); k < rgb.size(); k += 3) sum += rgb[k];
  return sum / double(rgb.size() / 3);
}
// The GL final pass's image of a scene under one light with no patch light (rows top to bottom).
std::vector<float> gl_lit_image(const Scene& s, const Patches& patches, const Light& l, const Camera& cam, int size) {
  Precomputed pre;
  pre.patches = patches;
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, s, pre);
  rt.set_lights(std::span<const Light>(&l, 1));
  return rt.render(cam, size, size, {}).rgb;
}
// The same at 16 patches.
std::vector<float> gl_lit_image(const Scene& s, const Light& l, const Camera& cam, int size) {
  SimplifyOptions so;
  so.patch_budget = 16;
  return gl_lit_image(s, simplify(s, so), l, cam, size);
}
// The path tracer's and the GL final pass's images of a scene under one light with no patch light
// (scenes whose indirect light is zero), `spp` samples per pixel for the first; a square `size`.
std::pair<std::vector<float>, std::vector<float>> pathtraced_and_gl(const Scene& s, const Patches& patches, const Light& l,
                                                                    const Camera& cam, int size, uint32_t spp) {
  RayScene rays(s);
  PathTraceOptions o;
  o.spp = spp;
  std::vector<float> pt = path_trace(s, rays, std::span<const Light>(&l, 1), cam, size, size, o);
  return {std::move(pt), gl_lit_image(s, patches, l, cam, size)};
}
}  // namespace

TEST_CASE("a checkerboard texture on a quad is reproduced per pixel under uniform light", "[gl][texture]") {
  // A 2 x 2 quad facing +z with an 8 x 8 texture of 2 x 2 squares (4 x 4 texels each) in two colours,
  // lit by a directional light along -z of irradiance E: every pixel is albedo x E / pi (one quad has
  // no indirect light). The colours are stored sRGB-encoded; albedo = factor x decoded texel.
  const uint8_t c0[3] = {200, 40, 40}, c1[3] = {30, 60, 220};
  Scene s;
  const uint32_t m = test::add_textured_material(s, glm::vec3(0.9f));
  s.textures.push_back(test::make_texture(8, 8, [&](int x, int y) {
    const uint8_t* c = ((x / 4) + (y / 4)) % 2 ? c1 : c0;
    return std::array<uint8_t, 3>{c[0], c[1], c[2]};
  }));
  s.positions = {{-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}};
  s.texcoords = {{0, 1}, {1, 1}, {1, 0}, {0, 0}};  // image rows top to bottom: the first row at y = +1
  s.triangles = {{0, 1, 2}, {0, 2, 3}};
  s.triangle_material = {m, m};
  s.triangle_group = {0, 0};
  s.groups = {"quad"};
  s = test::finished(s);
  Light l;
  l.type = Light::Type::kDirectional;
  l.direction = {0, 0, -1};
  const float e = 3.0f;
  l.intensity = glm::vec3(e);
  Camera cam;
  cam.eye = {0, 0, 3};
  cam.target = {0, 0, 0};
  cam.up = {0, 1, 0};
  cam.yfov = 2.0f * std::atan(1.0f / 3.0f);  // the quad fills the view
  const int size = 64;
  const std::vector<float> rgb = gl_lit_image(s, l, cam, size);
  // The centre of each square, in pixels (rows top to bottom): squares are 32 pixels across.
  for (int sy = 0; sy < 2; ++sy)
    for (int sx = 0; sx < 2; ++sx) {
      const uint8_t* c = (sx + sy) % 2 ? c1 : c0;
      const int px = 16 + 32 * sx, py = 16 + 32 * sy;
      for (int ch = 0; ch < 3; ++ch) {
        const float expected = 0.9f * srgb_to_linear(c[ch] / 255.0f) * e / float(M_PI);
        const float got = rgb[(size_t(py) * size + px) * 3 + ch];
        CAPTURE(sx, sy, ch, got, expected);
        CHECK(got == Approx(expected).epsilon(0.02));
      }
    }
}

TEST_CASE("the CPU texture lookup is bilinear between texel centres and wraps as its sampler says", "[scene][texture]") {
  Texture t;
  t.width = 2, t.height = 1;
  t.rgba = {0, 0, 0, 0, 255, 255, 255, 255};  // black transparent, white opaque
  CHECK(sample_texture(t, {0.25f, 0.5f}).r == Approx(0.0f).margin(1e-6));
  CHECK(sample_texture(t, {0.75f, 0.5f}).r == Approx(1.0f));
  CHECK(sample_texture(t, {0.5f, 0.5f}).a == Approx(0.5f));  // halfway between the two centres
  CHECK(sample_texture(t, {1.25f, 0.5f}).r == Approx(0.0f).margin(1e-6));  // repeat: u = 0.25
  t.wrap_s = Texture::Wrap::kClamp;
  CHECK(sample_texture(t, {1.25f, 0.5f}).r == Approx(1.0f));
  t.wrap_s = Texture::Wrap::kMirror;
  CHECK(sample_texture(t, {1.25f, 0.5f}).r == Approx(1.0f));  // mirrored: u = 0.75
}

TEST_CASE("a footprint along a texture's stripes keeps their contrast, one across them averages them, as the area under each does", "[scene][texture]") {
  // 64 x 64 texels of rows alternately white and black, 4 texels each (texel row y is white where
  // (y / 4) is even). At the centre of a white band, a footprint 16 texels long along the rows and
  // 1 texel wide covers only white: 1 (an isotropic level from its length would average 16 rows:
  // 0.5); the same footprint turned across the rows covers 4 bands: 0.5.
  auto grey_rows = [](int band) {  // rows alternately white and black, `band` texels each
    return [band](int, int y) { const uint8_t v = (y / band) % 2 ? 0 : 255; return std::array<uint8_t, 3>{v, v, v}; };
  };
  const MipTexture mip = make_mip_texture(test::make_texture(64, 64, grey_rows(4)));
  const glm::vec2 centre(0.5f, 2.0f / 64.0f);  // the middle of rows 0-3 (white)
  const float texel = 1.0f / 64.0f;
  CHECK(sample_footprint(mip, centre, {16 * texel, 0}, {0, texel}).r == Approx(1.0f).margin(1e-4));
  CHECK(sample_footprint(mip, centre, {0, 16 * texel}, {texel, 0}).r == Approx(0.5f).margin(0.02));
  CHECK(sample_mip(mip, centre, 4.0f).r == Approx(0.5f).margin(0.02));  // the isotropic level of the longer axis
  // A footprint of one texel each way is sample_mip at level 0 (its level, 0 - log2(sqrt 3), clamped);
  // beyond kMaxAnisotropy the taps stop at 16 and the level follows the longer axis / 16: 4 texels,
  // level 2 - log2(sqrt 3).
  CHECK(sample_footprint(mip, {0.3f, 0.7f}, {texel, 0}, {0, texel}) == sample_mip(mip, {0.3f, 0.7f}, 0.0f));
  const float level = 2.0f - 0.5f * std::log2(3.0f);
  glm::vec4 sum(0.0f);
  for (int i = 0; i < 16; ++i) sum += sample_mip(mip, centre + glm::vec2(64 * texel * ((float(i) + 0.5f) / 16.0f - 0.5f), 0.0f), level);
  CHECK(sample_footprint(mip, centre, {64 * texel, 0}, {0, 0.1f * texel}).r == Approx(sum.r / 16.0f).margin(1e-5));
  // The level of a 2 x 2 texel footprint: 1 - log2(sqrt 3) = 0.21, not 1. On rows alternately white
  // and black, one texel each, level 1 is grey (0.5) and level 0 at a white row's centre white, so
  // the footprint there reads 1 - 0.21 x 0.5 = 0.896 (level 1 would give 0.5).
  const MipTexture rows = make_mip_texture(test::make_texture(64, 64, grey_rows(1)));
  const float expected = 1.0f - (1.0f - 0.5f * std::log2(3.0f)) * 0.5f;
  CHECK(sample_footprint(rows, {0.5f, 0.5f / 64.0f}, {2 * texel, 0}, {0, 2 * texel}).r == Approx(expected).margin(1e-4));
}

TEST_CASE("a striped floor seen at a grazing angle is the box-filtered image at four times its resolution", "[texture]") {
  // A 40 x 40 floor (y = 0) with stripes of 1 unit running away from the camera, 40 repeats, under
  // a sun; the camera 1 unit above it looks 10 units ahead: the far stripes are a pixel or two wide
  // and hundreds of texels long per pixel. The final image (no transfer) against the same renderer
  // at 4 x 4 times the size, box-filtered down (each small pixel's footprint 16 times smaller): the
  // area filter gives within 6% (full resolution); a level from the footprint's length alone
  // blurs the far stripes to grey (measured 24% on this scene).
  Scene s;
  const uint32_t m = test::add_textured_material(s, glm::vec3(1.0f));
  s.textures.push_back(test::make_texture(16, 16, [](int x, int) {
    const uint8_t v = x < 8 ? 230 : 20;
    return std::array<uint8_t, 3>{v, v, v};
  }));
  s.positions = {{-20, 0, 20}, {20, 0, 20}, {20, 0, -20}, {-20, 0, -20}};
  s.texcoords = {{0, 0}, {40, 0}, {40, 40}, {0, 40}};  // u across the view (x), 40 stripes over the floor
  s.triangles = {{0, 1, 2}, {0, 2, 3}};
  s.triangle_material = {m, m};
  s.triangle_group = {0, 0};
  s.groups = {"floor"};
  s = test::finished(s);
  const RayScene rays(s);
  Light l;
  l.type = Light::Type::kDirectional;
  l.direction = glm::normalize(glm::vec3(0.3f, -1.0f, 0.2f));
  l.intensity = glm::vec3(3.0f);
  Camera cam;
  cam.eye = {0.3f, 1.0f, 15.0f};
  cam.target = {0.3f, 0.0f, 5.0f};
  cam.up = {0, 1, 0};
  cam.yfov = 0.6f;
  const int w = 64, h = 48, k = 4;
  const FinalImage image(s, rays);
  const std::vector<float> small = image.render(nullptr, {}, std::span<const Light>(&l, 1), cam, w, h, ImageOptions{});
  const std::vector<float> large = image.render(nullptr, {}, std::span<const Light>(&l, 1), cam, w * k, h * k, ImageOptions{});
  std::vector<float> reference(small.size(), 0.0f);
  for (int y = 0; y < h * k; ++y)
    for (int x = 0; x < w * k; ++x)
      for (int c = 0; c < 3; ++c) reference[(size_t(y / k) * w + x / k) * 3 + c] += large[(size_t(y) * w * k + x) * 3 + c] / float(k * k);
  const ImageError e = image_error(small, reference, w, h);
  CAPTURE(e.full, e.blocks);
  CHECK(e.full < 0.06);
}

TEST_CASE("an alpha-masked plate over a lit floor lets through its hole fraction, in rays, shadow maps and the path tracer",
          "[gl][texture][mask]") {
  // A 2 x 2 floor (albedo 0.5) under a 2 x 2 plate at height 1 (albedo 0: no indirect light) whose
  // mask repeats 4 x 4 times: an 8 x 8 texture with a 4 x 4 hole. Light: directional, straight down,
  // irradiance E. The hole fraction h (bilinear alpha < 0.5, as every method samples it) is counted
  // here on a fine grid of the texture; the floor must receive h E, the plate keep (1 - h) of its area.
  Scene s;
  const uint32_t floor = test::add_material(s, glm::vec3(0.5f)), plate = test::add_material(s, glm::vec3(0.0f));
  Material& pm = s.materials[plate];
  pm.masked = true;
  pm.alpha_texture = 0;
  pm.alpha_channel = 3;
  Texture t;
  t.width = t.height = 8;
  for (int y = 0; y < 8; ++y)
    for (int x = 0; x < 8; ++x) t.rgba.insert(t.rgba.end(), {0, 0, 0, uint8_t(x >= 2 && x < 6 && y >= 2 && y < 6 ? 0 : 255)});
  s.textures.push_back(t);
  s.positions = {{-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}, {-1, -1, 1}, {-1, 1, 1}, {1, 1, 1}, {1, -1, 1}};
  s.texcoords = {{0, 0}, {1, 0}, {1, 1}, {0, 1}, {0, 0}, {0, 4}, {4, 4}, {4, 0}};
  s.triangles = {{0, 1, 2}, {0, 2, 3}, {4, 5, 6}, {4, 6, 7}};  // the plate faces down
  s.triangle_material = {floor, floor, plate, plate};
  s.triangle_group = {0, 0, 1, 1};
  s.groups = {"floor", "plate"};
  s = test::finished(s);
  double holes = 0.0;
  const int grid = 512;
  for (int y = 0; y < grid; ++y)
    for (int x = 0; x < grid; ++x) holes += sample_texture(t, {(x + 0.5f) / grid, (y + 0.5f) / grid}).a < 0.5f;
  const double h = holes / (double(grid) * grid);
  CAPTURE(h);
  CHECK(h == Approx(0.244).margin(0.01));  // the 4 x 4 hole of 64 texels, its corners rounded by bilinear filtering

  Light l;
  l.type = Light::Type::kDirectional;
  l.direction = {0, 0, -1};
  const float e = 2.0f;
  l.intensity = glm::vec3(e);
  const test::DirectLight d = test::direct_light_cpu_and_gl(s, l, 400);
  double plate_area = 0.0, floor_area = 0.0, cpu = 0.0, gpu = 0.0;
  for (uint32_t i = 0; i < d.patches.size(); ++i) {
    if (d.patches.center[i].z > 0.5f) {
      plate_area += d.patches.area[i];
      continue;
    }
    floor_area += d.patches.area[i];
    cpu += d.patches.area[i] * d.cpu[i].g;
    gpu += d.patches.area[i] * d.gpu[i].g;
  }
  CHECK(plate_area == Approx(4.0 * (1.0 - h)).epsilon(0.02));
  CHECK(floor_area == Approx(4.0).epsilon(1e-4));
  CHECK(cpu / floor_area == Approx(h * e).epsilon(0.05));  // Embree's mask filter (shadow rays)
  CHECK(gpu / floor_area == Approx(h * e).epsilon(0.05));  // shadow maps with discard

  // Seen from between the two, looking down: the floor's radiance is 0.5 h E / pi on average, in the
  // path tracer and in the GL final pass (its direct light per pixel through the shadow maps).
  Camera cam;
  cam.eye = {0, 0, 0.5f};
  cam.target = {0, 0, 0};
  cam.up = {0, 1, 0};
  cam.yfov = glm::radians(90.0f);
  const double expected = 0.5 * h * e / M_PI;
  const auto [pt, gl_image] = pathtraced_and_gl(s, d.patches, l, cam, 48, 64);
  const RayScene rays(s);
  const std::vector<float> cpu_image = FinalImage(s, rays).render(nullptr, {}, std::span<const Light>(&l, 1), cam, 48, 48, ImageOptions{});
  CHECK(mean_channel(pt, 1) == Approx(expected).epsilon(0.03));
  // The final images sample the shadows of the 16 holes at 2 x 2 points a pixel (GL: through a
  // 512-texel shadow map with 4-tap PCF; the CPU image: with Embree's mask filter, one shadow ray
  // per pixel inside a surface): their means within 5%.
  CHECK(mean_channel(gl_image, 1) == Approx(expected).epsilon(0.05));
  CHECK(mean_channel(cpu_image, 1) == Approx(expected).epsilon(0.05));
}

TEST_CASE("each material samples its own texture, with masks and textures of other materials present", "[gl][texture]") {
  // Material 0: masked by texture 0 (a plain white mask, nothing cut); material 1: albedo texture 1,
  // uniformly red. Rendered side by side under the same light, the second quad is red, the first grey.
  Scene s;
  const uint32_t a = test::add_material(s, glm::vec3(0.5f)), b = test::add_material(s, glm::vec3(0.5f));
  s.materials[a].masked = true;
  s.materials[a].alpha_texture = 0;
  s.materials[b].albedo_texture = 1;
  s.materials[b].albedo_factor = glm::vec3(1.0f);
  Texture mask, red;
  mask.width = mask.height = red.width = red.height = 2;
  mask.rgba.assign(16, 255);
  for (int k = 0; k < 4; ++k) red.rgba.insert(red.rgba.end(), {255, 0, 0, 255});
  s.textures = {mask, red};
  s.positions = {{-1, -1, 0}, {0, -1, 0}, {0, 1, 0}, {-1, 1, 0}, {0, -1, 0}, {1, -1, 0}, {1, 1, 0}, {0, 1, 0}};
  s.texcoords = {{0, 0}, {1, 0}, {1, 1}, {0, 1}, {0, 0}, {1, 0}, {1, 1}, {0, 1}};
  s.triangles = {{0, 1, 2}, {0, 2, 3}, {4, 5, 6}, {4, 6, 7}};
  s.triangle_material = {a, a, b, b};
  s.triangle_group = {0, 0, 0, 0};
  s.groups = {"quads"};
  s = test::finished(s);
  Light l;
  l.type = Light::Type::kDirectional;
  l.direction = {0, 0, -1};
  l.intensity = glm::vec3(float(M_PI));
  Camera cam;
  cam.eye = {0, 0, 3};
  cam.target = {0, 0, 0};
  cam.up = {0, 1, 0};
  cam.yfov = 2.0f * std::atan(1.0f / 3.0f);
  const std::vector<float> rgb = gl_lit_image(s, l, cam, 32);
  auto px = [&](int x, int y) { return glm::vec3(rgb[(size_t(y) * 32 + x) * 3], rgb[(size_t(y) * 32 + x) * 3 + 1], rgb[(size_t(y) * 32 + x) * 3 + 2]); };
  CHECK(px(8, 16).r == Approx(0.5f).epsilon(0.02));  // albedo x E / pi with E = pi
  CHECK(px(8, 16).g == Approx(0.5f).epsilon(0.02));
  CHECK(px(24, 16).r == Approx(1.0f).epsilon(0.02));
  CHECK(px(24, 16).g == Approx(0.0f).margin(1e-3));
}

TEST_CASE("a double-sided quad lit from behind reflects from its back face the same as from its front", "[gl][double-sided]") {
  // A 2 x 2 quad (albedo 0.5, double-sided as glTF's doubleSided) facing +z, lit straight on from one
  // side at a time by a directional light of irradiance E and seen from that side: both sides show
  // 0.5 E / pi, in the path tracer and the final pass, and each side has patches of its own lit by E.
  Scene s;
  const uint32_t m = test::add_material(s, glm::vec3(0.5f));
  s.materials[m].double_sided = true;
  add_quad(s, {-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}, m);
  s = test::finished(s);
  REQUIRE(s.triangle_count() == 4);  // two triangles and their twins
  const float e = 2.0f;
  const double expected = 0.5 * e / M_PI;
  for (float side : {1.0f, -1.0f}) {
    CAPTURE(side);
    Light l;
    l.type = Light::Type::kDirectional;
    l.direction = {0, 0, -side};
    l.intensity = glm::vec3(e);
    const test::DirectLight d = test::direct_light_cpu_and_gl(s, l, 64);
    double lit_area = 0.0, dark_area = 0.0;
    for (uint32_t i = 0; i < d.patches.size(); ++i) {
      const bool facing = d.patches.normal[i].z * side > 0.99f;
      CHECK(std::abs(d.patches.normal[i].z) > 0.99f);
      (facing ? lit_area : dark_area) += d.patches.area[i];
      CHECK(d.cpu[i].g == Approx(facing ? e : 0.0f).margin(1e-4));
      CHECK(d.gpu[i].g == Approx(facing ? e : 0.0f).epsilon(0.01).margin(1e-3));
    }
    CHECK(lit_area == Approx(4.0).epsilon(1e-4));
    CHECK(dark_area == Approx(4.0).epsilon(1e-4));
    Camera cam;
    cam.eye = {0, 0, 2.0f * side};
    cam.target = {0, 0, 0};
    cam.up = {0, 1, 0};
    cam.yfov = glm::radians(40.0f);  // sees the quad only
    const auto [pt, gl_image] = pathtraced_and_gl(s, d.patches, l, cam, 32, 16);
    CHECK(mean_channel(pt, 1) == Approx(expected).epsilon(0.01));
    CHECK(mean_channel(gl_image, 1) == Approx(expected).epsilon(0.01));
  }
}

namespace {
// The Cornell box (standard view) by the compressed radiosity pipeline at about 800 patches and by the
// path tracer: the block error of the first against the second.
double cornell_block_error(const Scene& s) {
  SimplifyOptions so;
  so.patch_budget = 800;
  Precomputed d;
  d.patches = simplify(s, so);
  RayScene rays(s);
  const FormFactors f = form_factors(d.patches, rays, {});
  d.transport = compress(transport(f, d.patches, {}), d.patches, {});
  d.emitter_irradiance = direct_from_emitters(f, d.patches);
  d.sky_visibility = f.sky;
  d.receivers = make_receivers(s, d.patches, rays, d.emitter_irradiance, d.sky_visibility, {});
  Camera cam;
  cam.eye = {0, 1, 6.8f};
  cam.target = {0, 1, 0};
  cam.up = {0, 1, 0};
  cam.yfov = glm::radians(19.5f);
  const int size = 64;
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  FrameSettings fs;
  fs.image = FrameSettings::Where::kGl;
  FrameRenderer fr(s, d, ctx.get(), rays, fs);
  const gl::Image img = fr.render({}, cam, size, size, fr.compressed_cpu()).image;
  PathTraceOptions o;
  o.spp = 256;
  const std::vector<float> ref = path_trace(s, rays, {}, cam, size, size, o);
  return image_error(img.rgb, ref, size, size).blocks;
}
}  // namespace

TEST_CASE("the textured path tracer agrees with the textured radiosity image of a Cornell box as the untextured ones do",
          "[gl][texture][pathtrace]") {
  // CornellBox-Original with a two-colour checkerboard (4 x 4 squares: white and saturated blue) on
  // its back wall, projected along z. The radiosity image takes the texture per pixel and each
  // patch's albedo from the squares it covers; the path tracer takes it at every hit. Their block
  // error stays at the untextured box's (measured here in the same run), within one point.
  Scene plain = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  Scene textured = plain;
  Texture t;
  t.width = t.height = 32;
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 32; ++x) {
      const bool white = ((x / 8) + (y / 8)) % 2 == 0;
      t.rgba.insert(t.rgba.end(), {uint8_t(white ? 240 : 40), uint8_t(white ? 240 : 60), uint8_t(white ? 240 : 230), 255});
    }
  textured.textures = {t};
  const Bounds& b = textured.bounds;
  textured.texcoords.clear();
  for (const glm::vec3& p : textured.positions)
    textured.texcoords.push_back({(p.x - b.lo.x) / (b.hi.x - b.lo.x), (b.hi.y - p.y) / (b.hi.y - b.lo.y)});
  bool found = false;
  for (Material& m : textured.materials)
    if (m.name == "backWall") {
      m.albedo_factor = glm::vec3(1.0f);
      m.albedo_texture = 0;
      m.albedo = texture_mean(t);
      found = true;
    }
  REQUIRE(found);
  textured = test::finished(textured);
  const double e_plain = cornell_block_error(plain), e_textured = cornell_block_error(textured);
  CAPTURE(e_plain, e_textured);
  CHECK(e_plain < 0.06);
  CHECK(e_textured < e_plain + 0.01);
}
