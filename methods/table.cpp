// table.cpp - the table of rendering methods (table.hpp): the one list of the built-in rows (each
// made in its method's file), the parameter dictionary the rows read, and what --help, option
// validation and compare draw from the rows.
#include "methods/table.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

namespace radiosity {

// Each built-in row is made in its method's file.
Method pathtrace_method();  // methods/pathtrace.cpp
Method lpv_method();        // methods/lpv.cpp
Method vpl_method();        // methods/vpl.cpp
Method prt_method();        // methods/prt.cpp
Method vct_method();        // methods/vct.cpp

namespace {

// Function-local: made on first use, so a Registrar in another translation unit (whatever the
// order of static initialisation) adds to the table after the built-in rows.
std::vector<Method>& table() {
  static std::vector<Method> t = [] {
    std::vector<Method> rows = patch_methods();
    for (Method m : {pathtrace_method(), lpv_method(), vpl_method(), prt_method(), vct_method()}) rows.push_back(std::move(m));
    return rows;
  }();
  return t;
}

std::string listed(const std::vector<std::string>& names, const char* last) {
  std::string s;
  for (size_t k = 0; k < names.size(); ++k) s += (k ? (k + 1 == names.size() ? last : ", ") : "") + names[k];
  return s;
}

bool takes(const Method& m, const std::string& option) {
  return std::any_of(m.options.begin(), m.options.end(), [&](const OptionDoc& o) { return o.name == option; }) ||
         std::find(m.accepts.begin(), m.accepts.end(), option) != m.accepts.end();
}

}  // namespace

// ---- Parameters ----

bool Parameters::has(const std::string& key) const {
  if (!options.count(key)) return false;
  read_.insert(key);
  return true;
}

const std::string& Parameters::text(const std::string& key) const {
  read_.insert(key);
  return options.at(key);
}

uint64_t Parameters::integer(const std::string& key, uint64_t fallback, uint64_t lo, uint64_t hi) const {
  auto it = options.find(key);
  if (it == options.end()) return fallback;
  read_.insert(key);
  const std::string& s = it->second;
  char* end = nullptr;
  const unsigned long long v = std::strtoull(s.c_str(), &end, 10);
  if (s.empty() || s[0] == '-' || *end != '\0' || v < lo || v > hi)
    throw Error("--" + key + " must be a whole number in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got '" + s + "'");
  return v;
}

float Parameters::number(const std::string& key, float fallback) const {
  auto it = options.find(key);
  if (it == options.end()) return fallback;
  read_.insert(key);
  const std::string& s = it->second;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0' || !std::isfinite(v)) throw Error("--" + key + ": '" + s + "' is not a number");
  return float(v);
}

std::string Parameters::choice(const std::string& key, const std::string& fallback, const std::vector<std::string>& allowed) const {
  auto it = options.find(key);
  if (it == options.end()) return fallback;
  read_.insert(key);
  if (std::find(allowed.begin(), allowed.end(), it->second) == allowed.end())
    throw Error("--" + key + " must be " + listed(allowed, " or ") + ", got '" + it->second + "'");
  return it->second;
}

std::vector<std::string> Parameters::unused() const {
  std::vector<std::string> out;
  for (const auto& [key, value] : options)
    if (!read_.count(key)) out.push_back(key);
  return out;
}

// ---- the table ----

const std::vector<Method>& methods() { return table(); }

Registrar::Registrar(Method m) { table().push_back(std::move(m)); }

const Method& method_named(const std::string& name) {
  const std::vector<Method>& t = methods();
  for (const Method& m : t)
    if (m.name == name) return m;
  std::vector<std::string> names;
  for (const Method& m : t) names.push_back(m.name);
  throw Error("--method must be " + listed(names, " or ") + ", got '" + name + "'");
}

std::string methods_help(const std::string& indent) {
  std::vector<std::string> names;
  for (const Method& m : methods()) names.push_back(m.name);
  std::string s = indent + "--method ";
  for (size_t k = 0; k < names.size(); ++k) s += (k ? "|" : "") + names[k];
  s += " [--seed S]\n";
  for (const Method& m : methods()) {
    std::string line = indent + m.name + ":";
    for (const OptionDoc& o : m.options) line += " [--" + o.name + (o.form.empty() ? "" : " " + o.form) + "]";
    s += line + "\n";
    for (const std::string& h : m.help) s += indent + std::string(m.name.size() + 2, ' ') + h + "\n";
  }
  return s;
}

void check_method_options(const Parameters& p, const std::string& method, const std::vector<std::string>& common) {
  // Which methods take each option that not every method takes, from the rows: an option the
  // chosen method would ignore is an error naming it, never a silent no-op.
  const Method& chosen = method_named(method);
  for (const auto& [option, value] : p.options) {
    if (std::find(common.begin(), common.end(), option) != common.end() || takes(chosen, option)) continue;
    std::vector<std::string> users;
    for (const Method& m : methods())
      if (takes(m, option)) users.push_back(m.name);
    if (users.empty()) continue;  // not a method's option (the command's own): Args checked it
    throw Error("--" + option + " does not apply to --method " + method + " (it is an option of " + listed(users, " and ") + ")");
  }
}

void report_unused(const Parameters& p) {
  const std::vector<std::string> unused = p.unused();
  if (!unused.empty()) throw Error("--" + unused.front() + " was given but nothing read it");
}

std::vector<SweepRun> sweep_runs(const SweepContext& c, bool baselines) {
  std::vector<SweepRun> runs;
  for (const Method& m : methods()) {
    if (!m.sweep || (m.baseline && !baselines) || ((m.shares != Shares::kNothing) != (c.patches > 0))) continue;
    for (SweepRun r : m.sweep(c)) {
      r.method = m.name;
      runs.push_back(std::move(r));
    }
  }
  return runs;
}

void check_prt_scene(const Scene& scene) {
  size_t emissive = 0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t)
    emissive += glm::any(glm::greaterThan(scene.materials[scene.triangle_material[t]].emission, glm::vec3(0.0f)));
  if (emissive > 0)
    throw Error("--method prt carries distant light only (--sky, directional lights); the scene has " + std::to_string(emissive) +
                " emissive triangles (local lights: use --method radiosity, or a scene without emitters)");
}

}  // namespace radiosity
