// gl/gl.hpp - the small interface every GL pass draws through: a context (OSMesa or EGL surfaceless)
// and the table of GL entry points loaded from it. No GL library is linked: both backends hand out
// their own entry points, so OSMesa and EGL can live in one process (and OSMesa can go when Mesa
// drops it, 25.1).
#pragma once

#include <GL/glcorearb.h>

// glcorearb.h leaves out the pointer types of these GL 1.1 entry points.
typedef void(APIENTRYP PFNGLGENTEXTURESPROC)(GLsizei n, GLuint* textures);
typedef void(APIENTRYP PFNGLDELETETEXTURESPROC)(GLsizei n, const GLuint* textures);
typedef void(APIENTRYP PFNGLBINDTEXTUREPROC)(GLenum target, GLuint texture);
typedef void(APIENTRYP PFNGLDRAWARRAYSPROC)(GLenum mode, GLint first, GLsizei count);

#include <memory>
#include <string>

namespace radiosity::gl {

// X(type, name): glName loaded as api.name.
#define RADIOSITY_GL_FUNCTIONS(X)                                                                        \
  X(PFNGLGETSTRINGPROC, GetString) X(PFNGLGETINTEGERVPROC, GetIntegerv) X(PFNGLGETERRORPROC, GetError) \
  X(PFNGLENABLEPROC, Enable) X(PFNGLDISABLEPROC, Disable) X(PFNGLVIEWPORTPROC, Viewport)                \
  X(PFNGLCLEARPROC, Clear) X(PFNGLCLEARCOLORPROC, ClearColor) X(PFNGLDEPTHFUNCPROC, DepthFunc)          \
  X(PFNGLFINISHPROC, Finish) X(PFNGLPIXELSTOREIPROC, PixelStorei) X(PFNGLREADPIXELSPROC, ReadPixels)    \
  X(PFNGLCOLORMASKPROC, ColorMask) X(PFNGLDEPTHMASKPROC, DepthMask)                                     \
  X(PFNGLGENBUFFERSPROC, GenBuffers) X(PFNGLDELETEBUFFERSPROC, DeleteBuffers)                           \
  X(PFNGLBINDBUFFERPROC, BindBuffer) X(PFNGLBUFFERDATAPROC, BufferData)                                 \
  X(PFNGLBUFFERSUBDATAPROC, BufferSubData) X(PFNGLBINDBUFFERBASEPROC, BindBufferBase)                   \
  X(PFNGLGETBUFFERSUBDATAPROC, GetBufferSubData) X(PFNGLGENVERTEXARRAYSPROC, GenVertexArrays)           \
  X(PFNGLDELETEVERTEXARRAYSPROC, DeleteVertexArrays) X(PFNGLBINDVERTEXARRAYPROC, BindVertexArray)       \
  X(PFNGLENABLEVERTEXATTRIBARRAYPROC, EnableVertexAttribArray)                                          \
  X(PFNGLVERTEXATTRIBPOINTERPROC, VertexAttribPointer) X(PFNGLCREATESHADERPROC, CreateShader)           \
  X(PFNGLSHADERSOURCEPROC, ShaderSource) X(PFNGLCOMPILESHADERPROC, CompileShader)                       \
  X(PFNGLGETSHADERIVPROC, GetShaderiv) X(PFNGLGETSHADERINFOLOGPROC, GetShaderInfoLog)                   \
  X(PFNGLDELETESHADERPROC, DeleteShader) X(PFNGLCREATEPROGRAMPROC, CreateProgram)                       \
  X(PFNGLATTACHSHADERPROC, AttachShader) X(PFNGLLINKPROGRAMPROC, LinkProgram)                           \
  X(PFNGLGETPROGRAMIVPROC, GetProgramiv) X(PFNGLGETPROGRAMINFOLOGPROC, GetProgramInfoLog)               \
  X(PFNGLUSEPROGRAMPROC, UseProgram) X(PFNGLDELETEPROGRAMPROC, DeleteProgram)                           \
  X(PFNGLGETUNIFORMLOCATIONPROC, GetUniformLocation) X(PFNGLUNIFORM1IPROC, Uniform1i)                   \
  X(PFNGLUNIFORM1UIPROC, Uniform1ui) X(PFNGLUNIFORM1FPROC, Uniform1f) X(PFNGLUNIFORM3FPROC, Uniform3f)  \
  X(PFNGLUNIFORM3IPROC, Uniform3i) X(PFNGLUNIFORMMATRIX4FVPROC, UniformMatrix4fv)                       \
  X(PFNGLGENTEXTURESPROC, GenTextures) X(PFNGLDELETETEXTURESPROC, DeleteTextures)                       \
  X(PFNGLBINDTEXTUREPROC, BindTexture) X(PFNGLACTIVETEXTUREPROC, ActiveTexture)                         \
  X(PFNGLTEXPARAMETERIPROC, TexParameteri) X(PFNGLTEXIMAGE2DPROC, TexImage2D)                           \
  X(PFNGLTEXIMAGE3DPROC, TexImage3D) X(PFNGLCOMPRESSEDTEXIMAGE2DPROC, CompressedTexImage2D)             \
  X(PFNGLGENFRAMEBUFFERSPROC, GenFramebuffers) X(PFNGLDELETEFRAMEBUFFERSPROC, DeleteFramebuffers)       \
  X(PFNGLBINDFRAMEBUFFERPROC, BindFramebuffer) X(PFNGLFRAMEBUFFERTEXTURE2DPROC, FramebufferTexture2D)   \
  X(PFNGLFRAMEBUFFERTEXTURELAYERPROC, FramebufferTextureLayer)                                          \
  X(PFNGLCHECKFRAMEBUFFERSTATUSPROC, CheckFramebufferStatus) X(PFNGLDRAWBUFFERSPROC, DrawBuffers)       \
  X(PFNGLGENRENDERBUFFERSPROC, GenRenderbuffers) X(PFNGLDELETERENDERBUFFERSPROC, DeleteRenderbuffers)   \
  X(PFNGLBINDRENDERBUFFERPROC, BindRenderbuffer) X(PFNGLRENDERBUFFERSTORAGEPROC, RenderbufferStorage)   \
  X(PFNGLFRAMEBUFFERRENDERBUFFERPROC, FramebufferRenderbuffer) X(PFNGLDRAWARRAYSPROC, DrawArrays)       \
  X(PFNGLDISPATCHCOMPUTEPROC, DispatchCompute) X(PFNGLMEMORYBARRIERPROC, MemoryBarrier)                 \
  X(PFNGLBINDIMAGETEXTUREPROC, BindImageTexture) X(PFNGLBLENDFUNCPROC, BlendFunc)                       \
  X(PFNGLGETTEXIMAGEPROC, GetTexImage) X(PFNGLCLEARTEXIMAGEPROC, ClearTexImage)                         \
  X(PFNGLGENERATEMIPMAPPROC, GenerateMipmap) X(PFNGLTEXPARAMETERFPROC, TexParameterf)

struct Api {
#define RADIOSITY_GL_MEMBER(type, name) type name = nullptr;
  RADIOSITY_GL_FUNCTIONS(RADIOSITY_GL_MEMBER)
#undef RADIOSITY_GL_MEMBER
};

enum class Backend { kOsmesa, kEgl };
const char* backend_name(Backend b);

// A current GL 4.5 core context with no window; passes render into their own framebuffers.
class Context {
 public:
  virtual ~Context() = default;
  const Api& api() const { return api_; }
  std::string renderer() const;  // GL_RENDERER and GL_VERSION
  virtual void make_current() = 0;

 protected:
  // Fills api_ through `lookup` (the backend's get-proc-address); throws Error naming what is missing.
  void load(void* (*lookup)(const char*));
  Api api_;
};

// Throws radiosity::Error when the backend cannot give a 4.5 core context.
std::unique_ptr<Context> create_context(Backend backend);
std::unique_ptr<Context> create_osmesa_context();  // gl/osmesa.cpp
std::unique_ptr<Context> create_egl_context();     // gl/egl.cpp

// Compiles and links a program from sources (vertex + fragment, or compute alone); throws Error with
// the driver's log. Returns the program name.
GLuint build_program(const Api& gl, const char* vertex, const char* fragment);
GLuint build_compute(const Api& gl, const char* compute);
// Throws Error if glGetError reports anything, naming `where`.
void check(const Api& gl, const char* where);

}  // namespace radiosity::gl
