// gl/egl.cpp - the one translation unit that owns EGL: a surfaceless GL 4.5 core context
// (EGL_MESA_platform_surfaceless, EGL_KHR_no_config_context, EGL_KHR_surfaceless_context), which
// also runs on GPU drivers.
#include <EGL/egl.h>
#include <EGL/eglext.h>

#include <cstring>

#include "gl/gl.hpp"
#include "radiosity.hpp"

namespace radiosity::gl {

namespace {
class EglContext final : public Context {
 public:
  EglContext() {
    auto get_display = reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(eglGetProcAddress("eglGetPlatformDisplayEXT"));
    if (!get_display) throw Error("EGL: eglGetPlatformDisplayEXT is missing");
    display_ = get_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    if (display_ == EGL_NO_DISPLAY || !eglInitialize(display_, nullptr, nullptr))
      throw Error("EGL: no surfaceless display (EGL_MESA_platform_surfaceless)");
    if (!eglBindAPI(EGL_OPENGL_API)) throw Error("EGL: desktop OpenGL is not available");
    const EGLint attribs[] = {EGL_CONTEXT_MAJOR_VERSION, 4, EGL_CONTEXT_MINOR_VERSION, 5, EGL_CONTEXT_OPENGL_PROFILE_MASK,
                              EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL_NONE};
    context_ = eglCreateContext(display_, EGL_NO_CONFIG_KHR, EGL_NO_CONTEXT, attribs);
    if (context_ == EGL_NO_CONTEXT) throw Error("EGL: cannot create a GL 4.5 core context");
    make_current();
    load([](const char* name) { return reinterpret_cast<void*>(eglGetProcAddress(name)); });
  }
  ~EglContext() override {
    eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    eglDestroyContext(display_, context_);
    eglTerminate(display_);
  }
  void make_current() override {
    if (!eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, context_)) throw Error("EGL: cannot make the context current");
  }

 private:
  EGLDisplay display_ = EGL_NO_DISPLAY;
  EGLContext context_ = EGL_NO_CONTEXT;
};
}  // namespace

std::unique_ptr<Context> create_egl_context() { return std::make_unique<EglContext>(); }

}  // namespace radiosity::gl
