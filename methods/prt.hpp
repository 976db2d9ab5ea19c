// prt.hpp - precomputed radiance transfer with spherical harmonics (methods/prt.cpp; Sloan, Kautz
// and Snyder 2002), a baseline.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

class Parameters;  // methods/table.hpp

//
// `--method prt`: distant lighting (the sky, directional lights) as SH coefficients, each receiver
// of the final gather (make_receivers, kGather: the same receivers and the same lookup to the
// pixels as the radiosity method) with a transfer vector that turns them into irradiance.

constexpr uint32_t kMaxShOrder = 4;  // bands l < order; order 3: 9 coefficients, order 4: 16
// The real orthonormal SH basis at unit direction w: order^2 values y_{l(l+1)+m}(w) into out.
// Pre: 1 <= order <= kMaxShOrder.
void sh_basis(glm::vec3 w, uint32_t order, float* out);
// The window factor of band l for a series of `order` bands (Hanning; prt.cpp says why).
float sh_window(uint32_t l, uint32_t order);
// The factor that makes a windowed directional light's series give a surface facing the light
// exactly its irradiance E: 1 / sum_l h_l A_l (2l + 1) / (4 pi), A_l the clamped cosine's
// coefficients (pi, 2 pi / 3, pi / 4, 0). 1.200 at order 3, 1.103 at order 4.
float sh_directional_scale(uint32_t order);

struct PrtOptions {
  uint32_t order = 3;     // --sh-order; prt.cpp and the README say why 3
  uint32_t bounces = 16;  // interreflection passes (--prt-bounces)
  uint32_t rays = 256;    // visibility rays per receiver, rounded up to a square
  uint64_t seed = 1;
};

// Per receiver r: the shadowed transfer without interreflection T0 (one vector, the same for every
// channel), direct[r K + k], and the interreflected transfer (coloured by the albedos),
// total[(3 r + c) K + k]; K = order^2. Irradiance from lighting coefficients L: E_rc = sum_k T_rck L_ck.
struct PrtVectors {
  uint32_t order = 3, bounces = 0;
  std::vector<float> direct, total;
  size_t size() const { return order ? direct.size() / (size_t(order) * order) : 0; }
};

// Distant lighting projected into SH, 3 x order^2 coefficients (channel-major): a uniform sky of
// radiance `sky` and directional lights (a delta of irradiance E, windowed per band by sh_window
// and scaled by sh_directional_scale).
// Pre: every light is directional.
struct ShLight {
  uint32_t order = 3;
  std::vector<float> c;
};
ShLight sh_light(uint32_t order, glm::vec3 sky, std::span<const Light> directional);

// The transfer vectors of the receivers (Sloan et al. eq. 8, shadowed, with the interreflections
// of sec. 5): T0 from `rays` cosine-weighted rays over each receiver's sample points, a ray that
// escapes the scene adding pi / N y(w); then `bounces` passes T <- T0 + G (albedo T) through the
// final gather's rows G. Deterministic per seed, whatever the thread count. A closed scene gives
// zero transfer everywhere; an unoccluded plane's T0 is exactly pi y_0 in band 0.
// Pre: receivers of kind kGather with sample points. Cost O(R rays) rays + O(bounces nnz(G) 3 K).
PrtVectors prt_transfer(const Receivers& receivers, const RayScene& rays, const PrtOptions& options);

// Per frame: each receiver's irradiance from the lighting `total` through the interreflected
// transfer, less `less_direct` through the shadowed transfer T0 when given (the hybrid form: the
// lights' direct light then comes from the per-pixel shadow rays, so T0 L_dir is taken out); never
// below zero. O(R K).
std::vector<glm::vec3> prt_irradiance(const PrtVectors& transfer, const ShLight& total, const ShLight* less_direct = nullptr);

// --sh-order and --prt-bounces (the row's and `precompute --method prt`'s): order and bounces of a
// PrtOptions, the rest its defaults.
PrtOptions prt_options(const Parameters& p);

}  // namespace radiosity
