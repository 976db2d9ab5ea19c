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
