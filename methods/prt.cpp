// prt.cpp - diffuse precomputed radiance transfer with spherical harmonics (Sloan, Kautz and
// Snyder, "Precomputed Radiance Transfer for Real-Time Rendering in Dynamic, Low-Frequency Lighting
// Environments", SIGGRAPH 2002): per receiver a transfer vector that maps the SH coefficients of
// distant lighting to irradiance, shadowed and interreflected (the paper's sec. 5 "interreflected"
// transfer, iterated over bounces); per frame the lighting's projection and one dot product per
// receiver and channel.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>

#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "methods/table.hpp"
#include "formats/radz_prt.hpp"
#include "methods/prt.hpp"
#include "stages/final_image.hpp"

#include <chrono>

namespace radiosity {

void sh_basis(glm::vec3 w, uint32_t order, float* out) {
  assert(order >= 1 && order <= kMaxShOrder);
  // The real orthonormal basis, index l (l + 1) + m, w a unit vector (Sloan, "Stupid Spherical
  // Harmonics (SH) Tricks", GDC 2008, appendix: the polynomials in x, y, z; no Condon-Shortley
  // phase: projection and evaluation use the same basis, so the sign convention cancels).
  const float x = w.x, y = w.y, z = w.z;
  out[0] = 0.28209479f;  // 1 / (2 sqrt(pi))
  if (order < 2) return;
  out[1] = 0.48860251f * y;  // sqrt(3 / (4 pi))
  out[2] = 0.48860251f * z;
  out[3] = 0.48860251f * x;
  if (order < 3) return;
  out[4] = 1.09254843f * x * y;  // sqrt(15 / (4 pi))
  out[5] = 1.09254843f * y * z;
  out[6] = 0.31539157f * (3.0f * z * z - 1.0f);  // sqrt(5 / (16 pi))
  out[7] = 1.09254843f * x * z;
  out[8] = 0.54627422f * (x * x - y * y);  // sqrt(15 / (16 pi))
  if (order < 4) return;
  out[9] = 0.59004359f * y * (3.0f * x * x - y * y);  // sqrt(35 / (32 pi))
  out[10] = 2.89061144f * x * y * z;                  // sqrt(105 / (4 pi))
  out[11] = 0.45704580f * y * (5.0f * z * z - 1.0f);  // sqrt(21 / (32 pi))
  out[12] = 0.37317633f * z * (5.0f * z * z - 3.0f);  // sqrt(7 / (16 pi))
  out[13] = 0.45704580f * x * (5.0f * z * z - 1.0f);
  out[14] = 1.44530572f * z * (x * x - y * y);  // sqrt(105 / (16 pi))
  out[15] = 0.59004359f * x * (x * x - 3.0f * y * y);
}

float sh_window(uint32_t l, uint32_t order) {
  // Hanning window over the bands, h_l = (1 + cos(pi l / (order + 1))) / 2 (Sloan 2008, sec. 6
  // "windowing"): 1 at l = 0, so a light's power (its l = 0 coefficient) is kept; the higher bands
  // taper so that a delta's truncated series rings less (a smaller negative lobe behind a surface,
  // bounded in the tests). The window ends one band past the last kept one: ending at `order`
  // would drop the last band to a quarter at order 3 and blur the light further.
  return 0.5f * (1.0f + std::cos(float(M_PI) * float(l) / float(order + 1)));
}

float sh_directional_scale(uint32_t order) {
  // The window takes the series' higher bands down, and with them a facing surface's irradiance:
  // the clamped cosine's coefficients A_l (Ramamoorthi and Hanrahan 2001) against a delta's
  // y_lm(w) y_lm(w) summed over m, (2l + 1) / (4 pi), give 0.833 E at order 3 and 0.907 E at
  // order 4 where the light falls straight on. Scaling the projection so that this is E (as Sloan's
  // "Stupid SH Tricks" does for directional lights, 16 pi / 17 for the unwindowed order 3) keeps a
  // sun's power on the surfaces it lights best, the floor and roofs of an open scene, which is
  // where most of its bounce comes from; the blur towards grazing angles stays.
  assert(order >= 1 && order <= kMaxShOrder);
  const double a[kMaxShOrder] = {M_PI, 2.0 * M_PI / 3.0, M_PI / 4.0, 0.0};
  double e = 0.0;
  for (uint32_t l = 0; l < order; ++l) e += double(sh_window(l, order)) * a[l] * (2.0 * l + 1.0) / (4.0 * M_PI);
  return float(1.0 / e);
}

ShLight sh_light(uint32_t order, glm::vec3 sky, std::span<const Light> directional) {
  assert(order >= 1 && order <= kMaxShOrder);
  ShLight L;
  L.order = order;
  const uint32_t K = order * order;
  L.c.assign(3 * size_t(K), 0.0f);
  // A uniform sky of radiance S: the integral of S y_0 over the sphere, 4 pi S / (2 sqrt(pi)) =
  // 2 sqrt(pi) S; the other bands integrate to zero.
  for (int c = 0; c < 3; ++c) L.c[size_t(c) * K] = 2.0f * std::sqrt(float(M_PI)) * sky[c];
  float y[kMaxShOrder * kMaxShOrder];
  for (const Light& light : directional) {
    assert(light.type == Light::Type::kDirectional);
    // A directional light of irradiance E (on a surface facing it) is radiance E delta(w - w_l),
    // w_l the direction towards the light; its projection is E y_k(w_l), windowed per band.
    const glm::vec3 towards = -glm::normalize(light.direction);
    sh_basis(towards, order, y);
    const float scale = sh_directional_scale(order);
    for (uint32_t l = 0; l < order; ++l)
      for (uint32_t k = l * l; k < (l + 1) * (l + 1); ++k)
        for (int c = 0; c < 3; ++c) L.c[size_t(c) * K + k] += light.intensity[c] * scale * sh_window(l, order) * y[k];
  }
  return L;
}

PrtVectors prt_transfer(const Receivers& r, const RayScene& rays, const PrtOptions& options) {
  assert(options.order >= 1 && options.order <= kMaxShOrder);
  assert(r.kind == TransferKind::kGather && r.samples > 0);
  PrtVectors t;
  t.order = options.order;
  t.bounces = options.bounces;
  const uint32_t K = t.order * t.order;
  const uint32_t nr = uint32_t(r.size());
  t.direct.assign(size_t(nr) * K, 0.0f);
  t.total.assign(size_t(nr) * 3 * K, 0.0f);
  if (nr == 0) return t;  // no surface: nothing to transfer
  // The shadowed transfer (paper eq. 8): T_k = integral of V(w) max(0, n.w) y_k(w) dw, estimated
  // with cosine-weighted directions (pdf cos / pi): T_k = pi / N sum over rays that escape of
  // y_k(w). The N = s x s rays stratify the unit square before the warp (Malley's method) and take
  // the receiver's sample points in turn, so a receiver's own shadowing is seen across its area.
  const uint32_t s = std::max(1u, uint32_t(std::ceil(std::sqrt(double(options.rays)))));
  const uint32_t N = s * s, m = r.samples;
  const float eps = rays.epsilon();
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nr, 16), [&](const tbb::blocked_range<uint32_t>& range) {
    std::vector<Ray> batch(N);
    std::vector<Hit> hits(N);
    float y[kMaxShOrder * kMaxShOrder];
    for (uint32_t i = range.begin(); i != range.end(); ++i) {
      Rng rng(options.seed, 0x707274ull * 1000003ull + i);  // one stream per receiver: thread-independent
      for (uint32_t q = 0; q < N; ++q) {
        const size_t at = size_t(i) * m + q % m;
        const glm::vec3 n = r.sample_normal[at];
        glm::vec3 tx, bx;
        basis(n, tx, bx);
        const float u1 = (float(q / s) + rng.uniform()) / float(s), u2 = (float(q % s) + rng.uniform()) / float(s);
        const float rad = std::sqrt(u1), phi = 2.0f * float(M_PI) * u2;
        const glm::vec3 d = rad * std::cos(phi) * tx + rad * std::sin(phi) * bx + std::sqrt(std::max(0.0f, 1.0f - u1)) * n;
        // Lifted eps off its surface, the ray starts at t = 0: a sample point closer than eps to
        // a wall it meets (a corner of a closed box) would otherwise start past that wall and
        // escape (tnear = eps let 1 of the closed unit box's 1,944 receivers see the sky).
        batch[q] = Ray{r.sample_point[at] + eps * n, d, 0.0f, 1e30f};
      }
      rays.intersect(batch, hits);
      float* T = &t.direct[size_t(i) * K];
      for (uint32_t q = 0; q < N; ++q) {
        if (hits[q].triangle != UINT32_MAX) continue;  // blocked: the scene's own shadow
        sh_basis(batch[q].dir, t.order, y);
        for (uint32_t k = 0; k < K; ++k) T[k] += y[k];
      }
      for (uint32_t k = 0; k < K; ++k) T[k] *= float(M_PI) / float(N);
    }
  });
  // Interreflection (paper sec. 5, iterated): light reaching receiver r after a bounce off
  // receiver s is albedo_s times s's irradiance, through the gather's form factors G_rs = count /
  // rays (make_receivers): T^(b+1)_r = T^0_r + sum_s G_rs albedo_s T^(b)_s, per channel (albedo is
  // coloured). After B passes the transfer holds paths of up to B bounces (Jacobi, as receiver_light).
  for (uint32_t i = 0; i < nr; ++i)
    for (int c = 0; c < 3; ++c) std::copy_n(&t.direct[size_t(i) * K], K, &t.total[(size_t(i) * 3 + c) * K]);
  std::vector<float> next(t.total.size());
  const float inv = 1.0f / float(std::max(1u, r.rays));
  for (uint32_t b = 0; b < options.bounces; ++b) {
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nr, 64), [&](const tbb::blocked_range<uint32_t>& range) {
      for (uint32_t i = range.begin(); i != range.end(); ++i) {
        float* out = &next[size_t(i) * 3 * K];
        for (int c = 0; c < 3; ++c) std::copy_n(&t.direct[size_t(i) * K], K, out + size_t(c) * K);
        for (uint32_t e = r.row_begin[i]; e < r.row_begin[i + 1]; ++e) {
          const uint32_t j = r.row_receiver(e);
          const float g = inv * float(r.row_count[e]);
          const float* in = &t.total[size_t(j) * 3 * K];
          for (int c = 0; c < 3; ++c) {
            const float w = g * r.albedo[j][c];
            for (uint32_t k = 0; k < K; ++k) out[size_t(c) * K + k] += w * in[size_t(c) * K + k];
          }
        }
      }
    });
    std::swap(t.total, next);
  }
  return t;
}

std::vector<glm::vec3> prt_irradiance(const PrtVectors& t, const ShLight& total, const ShLight* less_direct) {
  assert(total.order == t.order && (!less_direct || less_direct->order == t.order));
  const uint32_t K = t.order * t.order;
  const size_t nr = t.direct.size() / K;
  std::vector<glm::vec3> e(nr);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, nr, 1024), [&](const tbb::blocked_range<size_t>& range) {
    for (size_t i = range.begin(); i != range.end(); ++i) {
      for (int c = 0; c < 3; ++c) {
        // One dot product per receiver and channel (paper eq. 9), and one more with the shadowed
        // transfer when the lights' direct light comes from elsewhere (the hybrid form).
        const float* T = &t.total[(i * 3 + size_t(c)) * K];
        const float* L = &total.c[size_t(c) * K];
        float v = 0.0f;
        for (uint32_t k = 0; k < K; ++k) v += T[k] * L[k];
        if (less_direct) {
          const float* D = &t.direct[i * K];
          const float* Ld = &less_direct->c[size_t(c) * K];
          for (uint32_t k = 0; k < K; ++k) v -= D[k] * Ld[k];
        }
        // A truncated, windowed series can dip below zero behind a surface (ringing): no surface
        // receives negative light.
        e[i][c] = std::max(0.0f, v);
      }
    }
  });
  return e;
}


// ---- the row (methods/table.hpp): distant light through SH transfer vectors ----

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

void check_prt_lights(std::span<const Light> lights) {
  for (const Light& l : lights)
    if (l.type != Light::Type::kDirectional)
      throw Error("--method prt carries distant light only (--sky, directional lights); light '" + l.name +
                  "' is not directional (use --method radiosity for point and spot lights)");
}

class PrtRun : public MethodRun {
 public:
  PrtRun(const MethodInputs& in, const MethodSettings& s, const PrtOptions& po, bool direct_sh)
      : s_(s), direct_sh_(direct_sh), image_(in.scene, in.rays) {
    // Distant light only (the paper's lighting model): the emitters inside the scene are local
    // light, which the SH of a distant environment cannot carry.
    check_prt_scene(in.scene);
    if (in.prt) {
      // Read from a .radz (`precompute --method prt`): its receivers and their transfer vectors.
      assert(in.precomputed && in.prt->size() == in.precomputed->receivers.size());
      receivers_ = in.precomputed->receivers;
      if (receivers_.pieces.begin.size() != in.scene.triangle_count() + 1)
        throw Error("the receivers' lookup was made for " + std::to_string(receivers_.pieces.begin.size() - 1) + " triangles, the scene has " +
                    std::to_string(in.scene.triangle_count()));
      transfer_ = *in.prt;
      bytes = {{"prt_transfer", double(transfer_.total.size() + transfer_.direct.size()) * 4}, {"receivers", double(receivers_.bytes())}};
      return;
    }
    // The receivers are the final gather's (make_receivers): the same lookup to the pixels as the
    // radiosity method, and their gather rows carry the interreflections. Their cell follows the
    // patches', so the patches are made first (no form factors: PRT needs none).
    auto t0 = Clock::now();
    const Patches patches = simplify(in.scene, s.pre.so);
    setup_seconds.push_back({"simplify", since(t0)});
    TransferOptions to = s.pre.tr;
    to.kind = TransferKind::kGather;
    // The rows serve every interreflection pass (prt_transfer): the reused rows' count, unless asked.
    if (to.rays == 0) to.rays = kGatherRaysReused;
    const std::vector<glm::vec3> none(patches.size(), glm::vec3(0.0f));  // no emitters
    const std::vector<float> no_sky(patches.size(), 0.0f);              // the sky goes through SH
    auto t1 = Clock::now();
    receivers_ = make_receivers(in.scene, patches, in.rays, none, no_sky, to);
    setup_seconds.push_back({"receivers", since(t1)});
    auto t2 = Clock::now();
    PrtOptions o = po;
    o.rays = to.rays;
    o.seed = s.pre.tr.seed;
    transfer_ = prt_transfer(receivers_, in.rays, o);
    setup_seconds.push_back({"prt_transfer", since(t2)});
    bytes = {{"prt_transfer", double(transfer_.total.size() + transfer_.direct.size()) * 4}, {"receivers", double(receivers_.bytes())}};
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    check_prt_lights(lights);
    Frame f;
    // The lighting's projection: the sky and every directional light (windowed), and in the hybrid
    // form the directional lights alone, whose direct part comes from the per-pixel shadow rays.
    auto t0 = Clock::now();
    const ShLight total = sh_light(transfer_.order, s_.frame.sky, lights);
    const ShLight direct = sh_light(transfer_.order, glm::vec3(0.0f), lights);
    const double t_project = since(t0);
    auto t1 = Clock::now();
    f.receiver = prt_irradiance(transfer_, total, direct_sh_ ? nullptr : &direct);
    const double t_dot = since(t1);
    auto t2 = Clock::now();
    ImageOptions io;
    io.supersample = s_.frame.supersample;
    io.sky = s_.frame.sky;
    io.adaptive = s_.frame.adaptive;
    f.image.width = width, f.image.height = height;
    f.image.rgb = image_.render(&receivers_, f.receiver, direct_sh_ ? std::span<const Light>() : lights, camera, width, height, io);
    const double t_image = since(t2);
    f.times = {{"sh_projection", t_project}, {"prt_dot", t_dot}, {"final_image_cpu", t_image}, {"frame", t_project + t_dot + t_image}};
    return f;
  }
  std::string summary() const override {
    return "PRT order " + std::to_string(transfer_.order) + " (" + std::to_string(transfer_.order * transfer_.order) + " coefficients), " +
           std::to_string(transfer_.bounces) + " bounces, " + (direct_sh_ ? "pure (direct light through SH)" : "hybrid (direct light per pixel)") +
           ", " + std::to_string(receivers_.size()) + " receivers, on the CPU";
  }

 private:
  MethodSettings s_;
  bool direct_sh_ = false;
  Receivers receivers_;
  PrtVectors transfer_;
  FinalImage image_;
};

}  // namespace

PrtOptions prt_options(const Parameters& p) {
  // Order 3 (9 coefficients) by default, Sloan et al.'s choice for diffuse transfer: the clamped
  // cosine's band 3 is zero (Ramamoorthi and Hanrahan 2001), so order 4 adds only what shadows and
  // bounces put there, for 16 / 9 the storage and the frame's dot products.
  PrtOptions o;
  o.order = uint32_t(p.integer("sh-order", o.order, 1, kMaxShOrder));
  o.bounces = uint32_t(p.integer("prt-bounces", o.bounces, 0, kMaxPrtBounces));
  return o;
}

Method prt_method() {
  Method m;
  m.name = "prt";
  m.precomputes = "the final gather's receivers and their SH transfer vectors, shadowed and interreflected (Sloan et al. 2002)";
  m.options = {{"sh-order", "1..4"}, {"prt-direct", "shadow|sh"}, {"prt-bounces", "K"}};
  m.accepts = {"frames", "patches", "gather-rays", "gather-subdivision", "gather-cells"};
  m.help = {"(distant light only: --sky and directional lights; shadow: their direct light per pixel; --patches N, --gather-rays R)"};
  m.render_command = m.radz_prt = m.setup_is_precompute = true;
  m.check_lights = check_prt_lights;
  m.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    const PrtOptions po = prt_options(p);
    const bool direct_sh = p.choice("prt-direct", "shadow", {"shadow", "sh"}) == "sh";
    const bool order_given = p.has("sh-order"), bounces_given = p.has("prt-bounces");
    return [=](const MethodInputs& in) {
      // Transfer vectors from a .radz as they are: an order or bounce count asked for that is not
      // theirs is an error, not a silent other image.
      if (in.prt && order_given && po.order != in.prt->order)
        throw Error(in.source, 0, "holds SH order " + std::to_string(in.prt->order) + " transfer vectors, not --sh-order " + std::to_string(po.order));
      if (in.prt && bounces_given && po.bounces != in.prt->bounces)
        throw Error(in.source, 0, "holds transfer vectors of " + std::to_string(in.prt->bounces) + " bounces, not --prt-bounces " + std::to_string(po.bounces));
      return std::make_unique<PrtRun>(in, s, po, direct_sh);
    };
  };
  // Where the scene has only distant light: orders 3 and 4, each as the hybrid and pure.
  m.sweep = [](const SweepContext& c) {
    std::vector<SweepRun> runs;
    for (uint32_t order : {3u, 4u})
      for (bool pure : {false, true})
        if (c.distant_light)
          runs.push_back({"", pure ? "PRT pure (direct light through SH)" : "PRT hybrid (direct light per pixel)", "order " + std::to_string(order), "",
                          {{"sh-order", std::to_string(order)}, {"prt-direct", pure ? "sh" : "shadow"}}});
    return runs;
  };
  m.fig7 = [](std::span<const Outcome> all, std::span<const Outcome>) {
    std::vector<size_t> best;
    for (size_t k = 0; k < all.size(); ++k)
      if (all[k].method == "prt" && (best.empty() || all[k].error < all[best[0]].error)) best = {k};
    return best;
  };
  return m;
}

}  // namespace radiosity
