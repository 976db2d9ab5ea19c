// gl/context.cpp - entry-point loading, backend choice and shader building, shared by both backends.
#include <string>

#include "gl/gl.hpp"
#include "radiosity.hpp"

namespace radiosity::gl {

const char* backend_name(Backend b) { return b == Backend::kEgl ? "egl" : "osmesa"; }

void Context::load(void* (*lookup)(const char*)) {
#define RADIOSITY_GL_LOAD(type, name)                                                     \
  api_.name = reinterpret_cast<type>(lookup("gl" #name));                                 \
  if (!api_.name) throw Error(std::string("GL: the context has no entry point gl") + #name);
  RADIOSITY_GL_FUNCTIONS(RADIOSITY_GL_LOAD)
#undef RADIOSITY_GL_LOAD
}

std::string Context::renderer() const {
  auto str = [&](GLenum e) {
    const GLubyte* s = api_.GetString(e);
    return s ? std::string(reinterpret_cast<const char*>(s)) : std::string("?");
  };
  return str(GL_RENDERER) + ", " + str(GL_VERSION);
}

std::unique_ptr<Context> create_context(Backend backend) {
  return backend == Backend::kEgl ? create_egl_context() : create_osmesa_context();
}

namespace {
GLuint compile(const Api& gl, GLenum kind, const char* source) {
  GLuint s = gl.CreateShader(kind);
  gl.ShaderSource(s, 1, &source, nullptr);
  gl.CompileShader(s);
  GLint ok = 0;
  gl.GetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[4096] = {};
    gl.GetShaderInfoLog(s, sizeof log, nullptr, log);
    gl.DeleteShader(s);
    std::string first(log);
    throw Error("GL: shader does not compile: " + first.substr(0, first.find('\n')));
  }
  return s;
}

GLuint link(const Api& gl, std::initializer_list<GLuint> shaders) {
  GLuint p = gl.CreateProgram();
  for (GLuint s : shaders) gl.AttachShader(p, s);
  gl.LinkProgram(p);
  for (GLuint s : shaders) gl.DeleteShader(s);
  GLint ok = 0;
  gl.GetProgramiv(p, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[4096] = {};
    gl.GetProgramInfoLog(p, sizeof log, nullptr, log);
    gl.DeleteProgram(p);
    std::string first(log);
    throw Error("GL: program does not link: " + first.substr(0, first.find('\n')));
  }
  return p;
}
}  // namespace

GLuint build_program(const Api& gl, const char* vertex, const char* fragment) {
  return link(gl, {compile(gl, GL_VERTEX_SHADER, vertex), compile(gl, GL_FRAGMENT_SHADER, fragment)});
}

GLuint build_compute(const Api& gl, const char* compute) { return link(gl, {compile(gl, GL_COMPUTE_SHADER, compute)}); }

void check(const Api& gl, const char* where) {
  const GLenum e = gl.GetError();
  if (e != GL_NO_ERROR) throw Error(std::string("GL error 0x") + [&] { char b[16]; std::snprintf(b, sizeof b, "%04x", e); return std::string(b); }() + " in " + where);
}

}  // namespace radiosity::gl
