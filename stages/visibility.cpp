// visibility.cpp - the one translation unit that owns Embree 3: device, scene over the full-resolution
// triangles, error callback, and batched ray queries (packets of 16, after Embree's tutorials/minimal).
#include "stages/visibility.hpp"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cstring>
#include <string>

#include "radiosity.hpp"

namespace radiosity {

namespace {
// Embree reports misuse and out-of-memory through this callback. It must not throw through Embree's
// frames, so it records the first message and the constructor throws after the build.
void on_embree_error(void* user, RTCError code, const char* message) {
  auto* first = static_cast<std::string*>(user);
  if (first->empty()) first->assign("embree error " + std::to_string(int(code)) + ": " + (message ? message : ""));
}
// Loads rays [base, base + 16) into a packet (lanes past the end are invalid copies of the last ray);
// returns how many are valid.
size_t fill_packet(std::span<const Ray> rays, size_t base, int valid[16], RTCRay16& packet) {
  const size_t m = std::min<size_t>(16, rays.size() - base);
  for (size_t k = 0; k < 16; ++k) {
    valid[k] = k < m ? -1 : 0;
    const Ray& r = rays[base + std::min(k, m - 1)];
    packet.org_x[k] = r.origin.x;
    packet.org_y[k] = r.origin.y;
    packet.org_z[k] = r.origin.z;
    packet.dir_x[k] = r.dir.x;
    packet.dir_y[k] = r.dir.y;
    packet.dir_z[k] = r.dir.z;
    packet.tnear[k] = r.tnear;
    packet.tfar[k] = r.tfar;
    packet.time[k] = 0.0f;
    packet.mask[k] = 0xffffffffu;
    packet.id[k] = unsigned(k);
    packet.flags[k] = 0;
  }
  return m;
}

// Alpha masks (glTF MASK, OBJ map_d): Embree calls this for every candidate hit of a masked geometry, in
// intersection and occlusion queries alike; a hit in a hole of the mask is rejected (valid = 0), so
// the ray goes on through it (Embree 3 "Filter Functions").
// Double-sided surfaces are a triangle and its twin of opposite winding (Scene::triangle_twin): a hit
// on the back of either is rejected too, so the ray reports the front of the other at the same place.
struct FilterData {
  Scene masks;                    // triangles, uv, materials, textures: what covered_at reads
  std::vector<glm::vec3> cross;   // per-triangle geometric normal (unnormalised)
  std::vector<uint8_t> has_twin;  // per triangle
};
void surface_filter(const RTCFilterFunctionNArguments* args) {
  const FilterData& f = *static_cast<const FilterData*>(args->geometryUserPtr);
  for (unsigned i = 0; i < args->N; ++i) {
    if (args->valid[i] == 0) continue;
    const uint32_t t = RTCHitN_primID(args->hit, args->N, i);
    if (f.has_twin[t]) {
      const glm::vec3 dir(RTCRayN_dir_x(args->ray, args->N, i), RTCRayN_dir_y(args->ray, args->N, i), RTCRayN_dir_z(args->ray, args->N, i));
      if (glm::dot(f.cross[t], dir) >= 0.0f) {
        args->valid[i] = 0;
        continue;
      }
    }
    if (!f.masks.covered_at(t, RTCHitN_u(args->hit, args->N, i), RTCHitN_v(args->hit, args->N, i))) args->valid[i] = 0;
  }
}

}  // namespace

struct RayScene::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<glm::vec3> cross;  // per-triangle geometric normal (unnormalised), for the front test
  std::string error;
  // What the surface filter reads, made when a material is masked or double-sided.
  std::unique_ptr<FilterData> filter;
};

RayScene::RayScene(const Scene& scene) : impl_(std::make_unique<Impl>()) {
  impl_->device = rtcNewDevice(nullptr);
  if (!impl_->device) throw Error("embree: cannot create a device");
  rtcSetDeviceErrorFunction(impl_->device, on_embree_error, &impl_->error);
  impl_->scene = rtcNewScene(impl_->device);
  rtcSetSceneBuildQuality(impl_->scene, RTC_BUILD_QUALITY_HIGH);
  // Watertight: Embree's robust mode (its watertight triangle test, robust traversal), so that a
  // ray through an edge two triangles share meets one of them; the fast test let such rays through
  // (a pixel of a closed furnace box dark, light escaping through edges). Its cost in rays per
  // second is measured in RESULTS.md ("At every scale", watertight rays).
  rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST);
  RTCGeometry geom = rtcNewGeometry(impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0,
                                                         RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                                         scene.positions.size()));
  for (size_t i = 0; i < scene.positions.size(); ++i)
    std::memcpy(v + 3 * i, &scene.positions[i], 3 * sizeof(float));
  auto* idx = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0,
                                                              RTC_FORMAT_UINT3, 3 * sizeof(uint32_t),
                                                              scene.triangles.size()));
  std::memcpy(idx, scene.triangles.data(), scene.triangles.size() * 3 * sizeof(uint32_t));
  if (std::any_of(scene.materials.begin(), scene.materials.end(), [](const Material& m) { return m.masked || m.double_sided; })) {
    auto f = std::make_unique<FilterData>();
    f->masks.triangles = scene.triangles;
    f->masks.texcoords = scene.texcoords;
    f->masks.triangle_material = scene.triangle_material;
    f->masks.materials = scene.materials;
    f->masks.textures = scene.textures;
    f->cross.resize(scene.triangles.size());
    f->has_twin.assign(scene.triangles.size(), 0);
    for (uint32_t t = 0; t < scene.triangles.size(); ++t) {
      f->cross[t] = scene.cross(t);
      f->has_twin[t] = t < scene.triangle_twin.size() && scene.triangle_twin[t] != UINT32_MAX;
    }
    impl_->filter = std::move(f);
    rtcSetGeometryUserData(geom, impl_->filter.get());
    rtcSetGeometryIntersectFilterFunction(geom, surface_filter);
    rtcSetGeometryOccludedFilterFunction(geom, surface_filter);
  }
  rtcCommitGeometry(geom);
  rtcAttachGeometry(impl_->scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(impl_->scene);
  if (!impl_->error.empty()) throw Error(impl_->error);
  impl_->cross.resize(scene.triangles.size());
  for (uint32_t t = 0; t < scene.triangles.size(); ++t) impl_->cross[t] = scene.cross(t);
  // Single-precision hits are accurate to about 1e-7 of the coordinates' magnitude; 1e-5 of the
  // scene's size clears that with margin and is far below any patch.
  float scale = std::max(scene.bounds.diagonal(),
                         std::max(glm::length(scene.bounds.lo), glm::length(scene.bounds.hi)));
  epsilon_ = 1e-5f * std::max(scale, 1e-6f);
}

RayScene::~RayScene() {
  if (impl_->scene) rtcReleaseScene(impl_->scene);
  if (impl_->device) rtcReleaseDevice(impl_->device);
}

void RayScene::intersect(std::span<const Ray> rays, std::span<Hit> hits, bool coherent) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = coherent ? RTC_INTERSECT_CONTEXT_FLAG_COHERENT : RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
  alignas(64) RTCRayHit16 packet;
  alignas(64) int valid[16];
  for (size_t base = 0; base < rays.size(); base += 16) {
    const size_t m = fill_packet(rays, base, valid, packet.ray);
    for (size_t k = 0; k < 16; ++k) {
      packet.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
      packet.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
    }
    rtcIntersect16(valid, impl_->scene, &context, &packet);
    for (size_t k = 0; k < m; ++k) {
      Hit& h = hits[base + k];
      if (packet.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID) {
        h = Hit{};
        continue;
      }
      h.triangle = packet.hit.primID[k];
      h.t = packet.ray.tfar[k];
      h.u = packet.hit.u[k], h.v = packet.hit.v[k];
      const Ray& r = rays[base + k];
      h.front = glm::dot(impl_->cross[h.triangle], r.dir) < 0.0f;
    }
  }
}

void RayScene::occluded(std::span<const Ray> rays, std::span<uint8_t> visible, bool coherent) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = coherent ? RTC_INTERSECT_CONTEXT_FLAG_COHERENT : RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
  alignas(64) RTCRay16 packet;
  alignas(64) int valid[16];
  for (size_t base = 0; base < rays.size(); base += 16) {
    const size_t m = fill_packet(rays, base, valid, packet);
    rtcOccluded16(valid, impl_->scene, &context, &packet);
    // Embree sets tfar to -inf for occluded rays.
    for (size_t k = 0; k < m; ++k) visible[base + k] = packet.tfar[k] >= 0.0f ? 1 : 0;
  }
}

}  // namespace radiosity
