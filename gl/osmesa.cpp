// gl/osmesa.cpp - the one translation unit that owns OSMesa: a GL 4.5 core context on Mesa's
// llvmpipe with a 1x1 off-screen buffer (every pass renders into its own framebuffer object).
#include <GL/osmesa.h>

#include "gl/gl.hpp"
#include "radiosity.hpp"

namespace radiosity::gl {

namespace {
class OsmesaContext final : public Context {
 public:
  OsmesaContext() {
    const int attribs[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 24, OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                           OSMESA_CONTEXT_MAJOR_VERSION, 4, OSMESA_CONTEXT_MINOR_VERSION, 5, 0};
    ctx_ = OSMesaCreateContextAttribs(attribs, nullptr);
    if (!ctx_) throw Error("OSMesa: cannot create a GL 4.5 core context");
    make_current();
    load([](const char* name) { return reinterpret_cast<void*>(OSMesaGetProcAddress(name)); });
  }
  ~OsmesaContext() override { OSMesaDestroyContext(ctx_); }
  void make_current() override {
    if (!OSMesaMakeCurrent(ctx_, pixel_, GL_UNSIGNED_BYTE, 1, 1)) throw Error("OSMesa: cannot make the context current");
  }

 private:
  OSMesaContext ctx_ = nullptr;
  unsigned char pixel_[4] = {};
};
}  // namespace

std::unique_ptr<Context> create_osmesa_context() { return std::make_unique<OsmesaContext>(); }

}  // namespace radiosity::gl
