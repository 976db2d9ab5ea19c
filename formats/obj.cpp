// formats/obj.cpp - OBJ + MTL loading through tinyobjloader, with a strict pre-pass that gives every
// syntax error, bad index and non-finite coordinate its file and line (tinyobjloader itself is lenient).
#include <tiny_obj_loader.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <span>
#include <sstream>
#include <tuple>

#include "radiosity.hpp"
#include "formats/scene.hpp"

namespace radiosity {
namespace {

// Parses one number token strictly; false if it is not a complete number.
bool parse_number(const std::string& token, double& value) {
  if (token.empty()) return false;
  char* end = nullptr;
  errno = 0;
  value = std::strtod(token.c_str(), &end);
  return end == token.c_str() + token.size();
}

bool parse_index(const std::string& token, long& value) {
  if (token.empty()) return false;
  char* end = nullptr;
  value = std::strtol(token.c_str(), &end, 10);
  return end == token.c_str() + token.size();
}

// Checks an OBJ index (1-based, or negative = relative to the elements read so far) against `count`.
void check_index(const std::string& file, int line, const std::string& token, long count,
                 const char* what) {
  long idx = 0;
  if (!parse_index(token, idx)) throw Error(file, line, std::string("malformed ") + what + " index '" + token + "'");
  long resolved = idx > 0 ? idx - 1 : count + idx;
  if (idx == 0 || resolved < 0 || resolved >= count)
    throw Error(file, line, std::string(what) + " index " + token + " out of range (" +
                                std::to_string(count) + " defined so far)");
}

// One line as tinyobjloader splits them: "\n", "\r\n" and a lone "\r" all end a line, so that the
// pre-pass and the parser count the same lines (and the same vertices before each face).
bool next_line(std::istream& in, std::string& line) {
  line.clear();
  std::streambuf* sb = in.rdbuf();
  for (;;) {
    const int c = sb->sbumpc();
    if (c == std::char_traits<char>::eof()) {
      if (line.empty()) in.setstate(std::ios::eofbit);
      return !line.empty();
    }
    if (c == '\n') return true;
    if (c == '\r') {
      if (sb->sgetc() == '\n') sb->sbumpc();
      return true;
    }
    line.push_back(char(c));
  }
}

// The strict pre-pass: the whole file is checked before tinyobjloader reads it.
void validate_obj(const std::string& file, std::istream& in) {
  std::string raw, line;
  long nv = 0, nvt = 0, nvn = 0;
  int line_no = 0, start_line = 0;
  while (next_line(in, raw)) {
    ++line_no;
    // An OBJ file is text; a NUL byte would end a token in the parser but not here.
    if (raw.find('\0') != std::string::npos) throw Error(file, line_no, "NUL byte in the file (not a text OBJ)");
    if (line.empty()) start_line = line_no;
    if (!raw.empty() && raw.back() == '\\') {  // line continuation
      raw.pop_back();
      line += raw + " ";
      continue;
    }
    line += raw;
    std::istringstream tokens(line);
    line.clear();
    std::string key;
    if (!(tokens >> key) || key[0] == '#') continue;
    std::vector<std::string> args;
    for (std::string t; tokens >> t;) {
      if (t[0] == '#') break;
      args.push_back(t);
    }
    if (key == "v" || key == "vn" || key == "vt") {
      size_t need = key == "vt" ? 1 : 3;
      if (args.size() < need)
        throw Error(file, start_line, "'" + key + "' needs " + std::to_string(need) + " numbers");
      for (size_t k = 0; k < args.size() && k < (key == "v" ? 6 : 3); ++k) {
        double x = 0;
        if (!parse_number(args[k], x))
          throw Error(file, start_line, "malformed number '" + args[k] + "' in '" + key + "'");
        if (!std::isfinite(x)) throw Error(file, start_line, "non-finite coordinate '" + args[k] + "'");
      }
      (key == "v" ? nv : key == "vn" ? nvn : nvt)++;
    } else if (key == "f") {
      if (args.size() < 3) throw Error(file, start_line, "face with fewer than 3 vertices");
      // tinyobjloader triangulates a polygon in time quadratic in its corners (a 100,000-corner face
      // took 32 s here; a million would hang for most of an hour): refuse such faces up front.
      constexpr size_t kMaxFaceVertices = 16384;
      if (args.size() > kMaxFaceVertices)
        throw Error(file, start_line, "face with " + std::to_string(args.size()) + " vertices, more than " +
                                          std::to_string(kMaxFaceVertices) + " (triangulate it before loading)");
      for (const std::string& a : args) {
        size_t s1 = a.find('/');
        check_index(file, start_line, a.substr(0, s1), nv, "vertex");
        if (s1 == std::string::npos) continue;
        size_t s2 = a.find('/', s1 + 1);
        std::string vt = a.substr(s1 + 1, s2 == std::string::npos ? std::string::npos : s2 - s1 - 1);
        if (!vt.empty()) check_index(file, start_line, vt, nvt, "texture coordinate");
        if (s2 != std::string::npos) check_index(file, start_line, a.substr(s2 + 1), nvn, "normal");
      }
    }
  }
}

// The whole file as bytes, or nothing when it cannot be opened. Only a regular file opens: a folder
// opens as an ifstream and would read as an empty file (an mtllib name "" is the OBJ's folder).
std::optional<std::string> file_bytes(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return std::nullopt;
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream s;
  s << in.rdbuf();
  return std::move(s).str();
}

std::span<const uint8_t> as_bytes(const std::string& s) { return {reinterpret_cast<const uint8_t*>(s.data()), s.size()}; }

// MTL files through tinyobjloader's parser, read here so that each file that loads enters the
// scene's SourceHash in the order the mtllib statements load them (formats/RADZ.md, FPRT).
class HashingMaterialReader : public tinyobj::MaterialReader {
 public:
  HashingMaterialReader(std::filesystem::path dir, SourceHash& hash) : dir_(std::move(dir)), hash_(hash) {}
  bool operator()(const std::string& name, std::vector<tinyobj::material_t>* materials, std::map<std::string, int>* map,
                  std::string* warn, std::string* err) override {
    const std::optional<std::string> bytes = file_bytes((dir_ / name).string());
    if (!bytes) {
      if (warn) *warn += "Material file [ " + name + " ] not found.\n";
      return false;
    }
    hash_.add_file(as_bytes(*bytes));
    std::istringstream in(*bytes);
    tinyobj::LoadMtl(map, materials, &in, warn, err);
    return true;
  }

 private:
  std::filesystem::path dir_;
  SourceHash& hash_;
};

// Ear clipping's limit: a face of more corners is cut as a fan (convex assumed), since the clipping
// below takes up to n^3 steps on an adversarial polygon; a wall's n-gon has tens.
constexpr size_t kMaxEarClipCorners = 256;

// The triangles (indices into `p`, the face's winding kept) of a planar polygon that may be concave,
// its holes bridged in as modellers write them (Blender's boolean: the outline, an edge to a hole,
// the hole the other way round, back): ear clipping (Eberly, "Triangulation by Ear Clipping", 2002)
// in the plane across the largest component of the face's Newell normal: repeatedly cut off a
// convex corner whose triangle holds no other corner. Collinear corners are dropped; a polygon with
// no ear left (self-intersecting) has its rest cut as a fan. A convex quad is split on its shorter
// diagonal and a convex polygon as the fan from its first corner: the triangles tinyobjloader
// made, whose order RADZ.md's TMAP is indexed by.
std::vector<std::array<uint32_t, 3>> ear_clip(const std::vector<glm::vec3>& p) {
  const size_t n = p.size();
  std::vector<std::array<uint32_t, 3>> out;
  auto fan = [&](const std::vector<uint32_t>& v) {
    for (size_t k = 1; k + 1 < v.size(); ++k) out.push_back({v[0], v[k], v[k + 1]});
  };
  std::vector<uint32_t> left(n);
  for (size_t k = 0; k < n; ++k) left[k] = uint32_t(k);
  glm::dvec3 normal(0.0);  // Newell's method: robust for a non-convex, slightly non-planar polygon
  for (size_t k = 0; k < n; ++k) {
    const glm::dvec3 a(p[k]), b(p[(k + 1) % n]);
    normal += glm::dvec3((a.y - b.y) * (a.z + b.z), (a.z - b.z) * (a.x + b.x), (a.x - b.x) * (a.y + b.y));
  }
  const glm::dvec3 m = glm::abs(normal);
  if (n == 3 || n > kMaxEarClipCorners || !(m.x + m.y + m.z > 0.0)) {
    fan(left);
    return out;
  }
  if (n == 4) {
    // A quad on its shorter diagonal, as tinyobjloader (and so RADZ.md's triangle order) split
    // quads before: (0 1 2)(0 2 3) when |p2 - p0| < |p3 - p1|, else (0 1 3)(1 2 3); kept where both
    // halves face the quad's way (a convex quad), ear clipping below for a concave one.
    auto sq = [&](size_t a, size_t b) {
      const glm::vec3 d = p[b] - p[a];
      return d.x * d.x + d.y * d.y + d.z * d.z;
    };
    const std::array<std::array<uint32_t, 3>, 2> split =
        sq(0, 2) < sq(1, 3) ? std::array<std::array<uint32_t, 3>, 2>{{{0, 1, 2}, {0, 2, 3}}} : std::array<std::array<uint32_t, 3>, 2>{{{0, 1, 3}, {1, 2, 3}}};
    auto facing = [&](const std::array<uint32_t, 3>& t) {
      return glm::dot(glm::cross(glm::dvec3(p[t[1]] - p[t[0]]), glm::dvec3(p[t[2]] - p[t[0]])), normal) > 0.0;
    };
    if (facing(split[0]) && facing(split[1])) return {split[0], split[1]};
  }
  // Project to 2D, axes chosen so that the polygon's own winding is counter-clockwise there.
  const int drop = m.x >= m.y && m.x >= m.z ? 0 : m.y >= m.z ? 1 : 2;
  const int u = (drop + 1) % 3, v = (drop + 2) % 3;
  const double flip = normal[drop] < 0.0 ? -1.0 : 1.0;
  std::vector<glm::dvec2> q(n);
  for (size_t k = 0; k < n; ++k) q[k] = glm::dvec2(p[k][u], flip * p[k][v]);
  auto area = [&](uint32_t a, uint32_t b, uint32_t c) {
    return (q[b].x - q[a].x) * (q[c].y - q[a].y) - (q[b].y - q[a].y) * (q[c].x - q[a].x);
  };
  while (left.size() > 3) {
    const size_t r = left.size();
    bool cut = false;
    // From the second corner on: a convex polygon is then cut as the fan from its first corner,
    // the triangles tinyobjloader made before.
    for (size_t step = 0; step < r && !cut; ++step) {
      const size_t k = (step + 1) % r;
      const uint32_t a = left[(k + r - 1) % r], b = left[k], c = left[(k + 1) % r];
      const double abc = area(a, b, c);
      if (abc == 0.0) {  // collinear: no triangle, the corner goes
        left.erase(left.begin() + std::ptrdiff_t(k));
        cut = true;
        break;
      }
      if (abc < 0.0) continue;  // reflex
      bool ear = true;
      for (uint32_t j : left) {
        if (j == a || j == b || j == c || q[j] == q[a] || q[j] == q[b] || q[j] == q[c]) continue;  // a bridge's twin corners
        if (area(a, b, j) > 0.0 && area(b, c, j) > 0.0 && area(c, a, j) > 0.0) {
          ear = false;
          break;
        }
      }
      if (!ear) continue;
      out.push_back({a, b, c});
      left.erase(left.begin() + std::ptrdiff_t(k));
      cut = true;
    }
    if (!cut) {  // no ear: not a simple polygon
      fan(left);
      return out;
    }
  }
  if (area(left[0], left[1], left[2]) != 0.0) out.push_back({left[0], left[1], left[2]});
  return out;
}

}  // namespace

Scene load_obj(const std::string& path) {
  const std::optional<std::string> text = file_bytes(path);
  if (!text) throw Error(path, 0, "cannot open file");
  {
    std::istringstream in(*text);
    validate_obj(path, in);
  }
  SourceHash hash;
  hash.add_file(as_bytes(*text));

  const std::filesystem::path dir = std::filesystem::path(path).parent_path();
  HashingMaterialReader mtl(dir, hash);
  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::vector<tinyobj::material_t> materials;
  std::string warn, err;
  std::istringstream in(*text);
  // Polygons as written: ear_clip below triangulates them (tinyobjloader's own triangulation, its
  // clipping past 4 corners, covered half the window of a wall with one bridged in).
  if (!tinyobj::LoadObj(&attrib, &shapes, &materials, &warn, &err, &in, &mtl, /*triangulate=*/false,
                        /*default_vcols_fallback=*/false)) {
    std::string message = err;
    while (!message.empty() && (message.back() == '\n' || message.back() == '\r')) message.pop_back();
    throw Error(path, 0, message.empty() ? "cannot parse" : message);
  }
  Scene scene;
  scene.source = path;
  if (!warn.empty()) {
    std::istringstream w(warn);
    for (std::string l; std::getline(w, l);)
      if (!l.empty()) scene.warnings.push_back(path + ": " + l);
  }

  // Materials: Kd x mean(map_Kd) is the albedo, Ke the emitted radiance (REFERENCE.md units). A
  // texture that is read enters the SourceHash after the MTL files, in material order.
  // A material's image (map_Kd, map_d) by file name: read once however many materials name it, and
  // entered in the SourceHash at each naming, in material order (RADZ.md, FPRT); -1 with a warning
  // when it cannot be read.
  std::map<std::string, int> texture_of;
  auto texture = [&](const std::string& file, const char* what, const std::string& material) -> int {
    // The OBJ's folder, not the MTL's (as tinyobjloader resolves nothing itself); the file enters
    // the hash if it opens, whether or not it decodes, so that the hash needs no image decoder.
    const std::string tex = (dir / file).string();
    if (const std::optional<std::string> bytes = file_bytes(tex)) hash.add_file(as_bytes(*bytes));
    try {
      auto known = texture_of.find(tex);
      if (known == texture_of.end()) {
        scene.textures.push_back(read_texture(tex));
        known = texture_of.emplace(tex, int(scene.textures.size()) - 1).first;
      }
      return known->second;
    } catch (const Error& e) {
      scene.warnings.push_back(std::string(e.what()) + " (" + what + " of '" + material + "' ignored)");
      return -1;
    }
  };
  std::vector<std::string> unmodelled;  // named in one warning
  for (const tinyobj::material_t& m : materials) {
    Material mat;
    mat.name = m.name;
    mat.albedo = mat.albedo_factor = {m.diffuse[0], m.diffuse[1], m.diffuse[2]};
    mat.emission = {m.emission[0], m.emission[1], m.emission[2]};
    if (!m.diffuse_texname.empty()) {
      if (const int t = texture(m.diffuse_texname, "map_Kd", m.name); t >= 0) {
        mat.albedo_texture = t;
        mat.albedo = mat.albedo_factor * texture_mean(scene.textures[size_t(t)]);
      }
    }
    // map_d: an alpha mask (the image's alpha, or a grey image's value) kept where >= 0.5.
    if (!m.alpha_texname.empty()) {
      if (const int t = texture(m.alpha_texname, "map_d", m.name); t >= 0) {
        const Texture& tex = scene.textures[size_t(t)];
        bool has_alpha = false;
        for (size_t k = 3; k < tex.rgba.size() && !has_alpha; k += 4) has_alpha = tex.rgba[k] != 255;
        mat.masked = true;
        mat.alpha_texture = t;
        mat.alpha_channel = has_alpha ? 3 : 0;
      }
    }
    // What the method does not model: the material is then diffuse with its Kd (one warning for
    // all such materials, below). (Ni and Tf only act with the refracting and transparent illum
    // models 4-7.)
    const bool specular = m.specular[0] > 0.0f || m.specular[1] > 0.0f || m.specular[2] > 0.0f;
    if ((m.illum >= 3 && m.illum <= 7) || specular)
      unmodelled.push_back("'" + m.name + "' (" + (specular ? "Ks" : "") + (specular && m.illum >= 3 && m.illum <= 7 ? ", " : "") +
                           (m.illum >= 3 && m.illum <= 7 ? "illum " + std::to_string(m.illum) : "") + ")");
    scene.materials.push_back(mat);
  }
  if (!unmodelled.empty())
    scene.warnings.push_back(path + ": " + std::to_string(unmodelled.size()) + " of " + std::to_string(scene.materials.size()) +
                             " materials have a specular Ks or a reflective illum model (3-7), treated as diffuse with their Kd: " +
                             name_list(unmodelled));
  scene.source_hash = hash.value;
  const uint32_t default_material = uint32_t(scene.materials.size());
  bool used_default = false;

  // OBJ normals and texture coordinates belong to face corners.
  const bool has_normals = !attrib.normals.empty();
  // A vertex here is one (position, normal, texture coordinate) triple of the file.
  const bool has_texcoords = !attrib.texcoords.empty();
  std::map<std::tuple<int, int, int>, uint32_t> vertex_of;
  const long positions = long(attrib.vertices.size() / 3), normals = long(attrib.normals.size() / 3),
             texcoords = long(attrib.texcoords.size() / 2);
  auto vertex = [&](const tinyobj::index_t& ix) {
    // The pre-pass checked every index; this guards the arrays should the parser still read a
    // face differently (a crash is never the answer to a file nobody here wrote).
    if (ix.vertex_index < 0 || ix.vertex_index >= positions || ix.normal_index >= normals || ix.texcoord_index >= texcoords)
      throw Error(path, 0, "a face refers to vertex " + std::to_string(ix.vertex_index + 1) + " of " +
                               std::to_string(positions) + " as the OBJ parser reads the file");
    int vn = has_normals ? ix.normal_index : -1, vt = has_texcoords ? ix.texcoord_index : -1;
    auto [it, inserted] = vertex_of.try_emplace({ix.vertex_index, vn, vt}, uint32_t(scene.positions.size()));
    if (inserted) {
      const float* p = &attrib.vertices[3 * size_t(ix.vertex_index)];
      scene.positions.push_back({p[0], p[1], p[2]});
      // OBJ's v grows upwards in the image, glTF's (ours) downwards from the first row.
      if (has_texcoords)
        scene.texcoords.push_back(vt >= 0 ? glm::vec2(attrib.texcoords[2 * size_t(vt)], 1.0f - attrib.texcoords[2 * size_t(vt) + 1])
                                          : glm::vec2(0.0f));
      if (has_normals) {
        glm::vec3 n(0.0f);
        if (vn >= 0) n = {attrib.normals[3 * size_t(vn)], attrib.normals[3 * size_t(vn) + 1],
                          attrib.normals[3 * size_t(vn) + 2]};
        scene.normals.push_back(n);
      }
    }
    return it->second;
  };
  std::vector<uint32_t> corner;  // a face's vertices, reused from face to face
  std::vector<glm::vec3> at;     // and their positions
  for (const tinyobj::shape_t& shape : shapes) {
    uint32_t group = uint32_t(scene.groups.size());
    scene.groups.push_back(shape.name);
    const auto& mesh = shape.mesh;
    size_t offset = 0;
    for (size_t f = 0; f < mesh.num_face_vertices.size(); ++f) {
      const size_t nfv = mesh.num_face_vertices[f];
      if (nfv >= 3) {
        const int mid = mesh.material_ids[f];
        const uint32_t material = mid >= 0 && size_t(mid) < scene.materials.size() ? uint32_t(mid) : default_material;
        used_default |= material == default_material;
        corner.resize(nfv), at.resize(nfv);
        for (size_t k = 0; k < nfv; ++k) corner[k] = vertex(mesh.indices[offset + k]), at[k] = scene.positions[corner[k]];
        auto add = [&](uint32_t a, uint32_t b, uint32_t c) {
          scene.triangles.push_back(glm::uvec3(corner[a], corner[b], corner[c]));
          scene.triangle_material.push_back(material);
          scene.triangle_group.push_back(group);
        };
        if (nfv == 3) add(0, 1, 2);  // most faces: no triangulation to run
        else
          for (const std::array<uint32_t, 3>& t : ear_clip(at)) add(t[0], t[1], t[2]);
      }
      offset += nfv;
    }
  }
  if (used_default) scene.materials.push_back(Material{"default", glm::vec3(0.8f), glm::vec3(0.0f), false});
  // Faces with a normal index on some corners only leave zero normals: fall back to none.
  if (has_normals)
    for (const glm::vec3& n : scene.normals)
      if (glm::dot(n, n) == 0.0f) {
        scene.normals.clear();
        break;
      }
  finish_scene(scene, path);
  return scene;
}

}  // namespace radiosity
