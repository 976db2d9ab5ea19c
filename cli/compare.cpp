// compare.cpp - `radiosity compare`: every method on one scene against the reference, error versus
// per-frame time, as a CSV table, an SVG chart and contact sheets.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "cli/cli.hpp"
#include "gl/passes.hpp"
#include "stages/progress.hpp"
#include "radiosity.hpp"
#include "stages/visibility.hpp"
#include "formats/files.hpp"
#include "methods/metrics.hpp"

namespace radiosity::cli {

// ---- radiosity compare: every method on one scene, error against the reference versus time ----

struct CompareRow {
  std::string method, series, param;
  uint32_t patches = 0;
  double frame_seconds = 0.0, precompute_seconds = 0.0, bytes = 0.0;
  ImageError error;
  glm::dvec3 mean_ratio{0.0};  // the image's mean over the reference's, per channel (a bias shows here)
  std::string image;
};

// Per channel, the mean of `image` over the mean of `reference`.
glm::dvec3 mean_ratio(const std::vector<float>& image, const std::vector<float>& reference) {
  glm::dvec3 a(0.0), b(0.0);
  for (size_t k = 0; k < image.size(); ++k) a[int(k % 3)] += image[k], b[int(k % 3)] += reference[k];
  return {b.x > 0 ? a.x / b.x : 0.0, b.y > 0 ? a.y / b.y : 0.0, b.z > 0 ? a.z / b.z : 0.0};
}

std::string xml_escape(const std::string& s) {
  std::string o;
  for (char c : s) o += c == '<' ? "&lt;" : c == '>' ? "&gt;" : c == '&' ? "&amp;" : std::string(1, c);
  return o;
}

void write_text(const std::string& path, const std::string& text) {
  write_file_atomic(path, std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(text.data()), text.size()));
}

// A PNG beside an SVG through rsvg-convert (librsvg), when it is installed.
bool svg_to_png(const std::string& svg, const std::string& png) {
  if (std::system("command -v rsvg-convert >/dev/null 2>&1") != 0) return false;
  const std::string cmd = "rsvg-convert -b white -o '" + png + "' '" + svg + "'";
  return std::system(cmd.c_str()) == 0;
}

// Error (8x8 blocks) against per-frame time, log-log, one polyline per series.
std::string error_chart(const std::vector<CompareRow>& rows, const std::string& title) {
  double tmin = INFINITY, tmax = 0.0, emin = INFINITY, emax = 0.0;
  for (const CompareRow& r : rows) {
    if (!(r.frame_seconds > 0.0) || !(r.error.blocks > 0.0)) continue;
    tmin = std::min(tmin, r.frame_seconds), tmax = std::max(tmax, r.frame_seconds);
    emin = std::min(emin, r.error.blocks), emax = std::max(emax, r.error.blocks);
  }
  const double lt0 = std::floor(std::log10(tmin)), lt1 = std::ceil(std::log10(tmax));
  const double le0 = std::floor(std::log10(emin)), le1 = std::ceil(std::log10(emax));
  const double W = 760, H = 520, L = 80, R = 220, T = 40, B = 60;
  auto X = [&](double t) { return L + (std::log10(t) - lt0) / std::max(lt1 - lt0, 1.0) * (W - L - R); };
  auto Y = [&](double e) { return H - B - (std::log10(e) - le0) / std::max(le1 - le0, 1.0) * (H - T - B); };
  std::string svg = "<svg xmlns='http://www.w3.org/2000/svg' width='" + std::to_string(int(W)) + "' height='" + std::to_string(int(H)) +
                    "' font-family='sans-serif' font-size='12'>\n";
  svg += "<text x='" + std::to_string(int(L)) + "' y='24' font-size='15'>" + xml_escape(title) + "</text>\n";
  char buf[256];
  for (double d = lt0; d <= lt1; d += 1.0) {
    std::snprintf(buf, sizeof buf, "<line x1='%.1f' y1='%.1f' x2='%.1f' y2='%.1f' stroke='#ddd'/><text x='%.1f' y='%.1f' text-anchor='middle'>1e%d s</text>\n",
                  X(std::pow(10, d)), T, X(std::pow(10, d)), H - B, X(std::pow(10, d)), H - B + 18, int(d));
    svg += buf;
  }
  for (double d = le0; d <= le1; d += 1.0) {
    std::snprintf(buf, sizeof buf, "<line x1='%.1f' y1='%.1f' x2='%.1f' y2='%.1f' stroke='#ddd'/><text x='%.1f' y='%.1f' text-anchor='end'>%g</text>\n",
                  L, Y(std::pow(10, d)), W - R, Y(std::pow(10, d)), L - 6, Y(std::pow(10, d)) + 4, std::pow(10, d));
    svg += buf;
  }
  std::snprintf(buf, sizeof buf, "<text x='%.1f' y='%.1f' text-anchor='middle'>time per frame, final image included (s)</text>\n", (L + W - R) / 2, H - 14);
  svg += buf;
  std::snprintf(buf, sizeof buf, "<text transform='translate(18,%.1f) rotate(-90)' text-anchor='middle'>relative RMSE, 8x8 blocks (capped at 1)</text>\n", (T + H - B) / 2);
  svg += buf;
  std::vector<std::string> series;
  for (const CompareRow& r : rows)
    if (std::find(series.begin(), series.end(), r.series) == series.end()) series.push_back(r.series);
  const char* colours[] = {"#000000", "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
                           "#e377c2", "#17becf", "#7f7f7f", "#bcbd22", "#393b79", "#e7ba52", "#843c39"};
  const size_t ncolours = std::size(colours);
  for (size_t k = 0; k < series.size(); ++k) {
    std::vector<const CompareRow*> pts;
    for (const CompareRow& r : rows)
      if (r.series == series[k] && r.frame_seconds > 0.0 && r.error.blocks > 0.0) pts.push_back(&r);
    std::sort(pts.begin(), pts.end(), [](auto a, auto b) { return a->frame_seconds < b->frame_seconds; });
    const char* c = colours[k % ncolours];
    std::string line;
    for (const CompareRow* r : pts) {
      std::snprintf(buf, sizeof buf, "%.1f,%.1f ", X(r->frame_seconds), Y(r->error.blocks));
      line += buf;
    }
    svg += "<polyline fill='none' stroke='" + std::string(c) + "' stroke-width='1.5' points='" + line + "'/>\n";
    for (const CompareRow* r : pts) {
      std::snprintf(buf, sizeof buf, "<circle cx='%.1f' cy='%.1f' r='3' fill='%s'><title>%s %s: %.4f</title></circle>\n", X(r->frame_seconds),
                    Y(r->error.blocks), c, xml_escape(r->series).c_str(), xml_escape(r->param).c_str(), r->error.blocks);
      svg += buf;
    }
    std::snprintf(buf, sizeof buf, "<rect x='%.1f' y='%.1f' width='12' height='3' fill='%s'/><text x='%.1f' y='%.1f'>%s</text>\n", W - R + 16,
                  T + 18.0 * k + 6, c, W - R + 34, T + 18.0 * k + 11, xml_escape(series[k]).c_str());
    svg += buf;
  }
  return svg + "</svg>\n";
}

// A label's width in the sheet's 11 px sans-serif, from above: 0.62 em a character (DejaVu Sans's
// widest lower-case and digits are 0.6-0.65 em), so that a cell is wide enough for its labels.
int label_width(const std::string& text) { return int(std::ceil(text.size() * 11 * 0.62)); }

// The images in a grid, each with its method, its errors against the reference (relative RMSE in
// 8 x 8 blocks and at full resolution) and its time per frame; a header says what they are. Images
// embedded as PNG data; every cell as wide as its widest label, so that no label runs into the next.
std::string contact_sheet(const std::vector<CompareRow>& rows, const std::string& dir, int w, int h, const std::string& header) {
  auto line1 = [](const CompareRow& r) { return r.series + " " + r.param; };
  auto line2 = [](const CompareRow& r) {
    char buf[128];
    std::snprintf(buf, sizeof buf, "blocks %.1f%%, full %.1f%%, %.3g s", 100.0 * r.error.blocks, 100.0 * r.error.full, r.frame_seconds);
    return std::string(buf);
  };
  int widest = std::max(w, label_width("path tracer (reference)"));
  for (const CompareRow& r : rows) widest = std::max({widest, label_width(line1(r)), label_width(line2(r))});
  const int cols = 6, cw = widest + 16, ch = h + 44, top = 30;
  const int n = int(rows.size()) + 1;
  const int H = top + ((n + cols - 1) / cols) * ch + 10;
  const int W = std::max(cols * cw + 10, label_width(header) + 20);
  std::string svg = "<svg xmlns='http://www.w3.org/2000/svg' xmlns:xlink='http://www.w3.org/1999/xlink' width='" + std::to_string(W) +
                    "' height='" + std::to_string(H) + "' font-family='sans-serif' font-size='11'>\n";
  svg += "<text x='10' y='18'>" + xml_escape(header) + "</text>\n";
  auto cell = [&](int k, const std::string& image, const std::string& l1, const std::string& l2) {
    const int x = 10 + (k % cols) * cw, y = top + (k / cols) * ch;
    std::ifstream in(dir + "/" + image, std::ios::binary);
    const std::vector<uint8_t> png((std::istreambuf_iterator<char>(in)), {});
    svg += "<image x='" + std::to_string(x) + "' y='" + std::to_string(y) + "' width='" + std::to_string(w) + "' height='" + std::to_string(h) +
           "' xlink:href='data:image/png;base64," + base64(png) + "'/>\n";
    svg += "<text x='" + std::to_string(x) + "' y='" + std::to_string(y + h + 14) + "'>" + xml_escape(l1) + "</text>\n";
    svg += "<text x='" + std::to_string(x) + "' y='" + std::to_string(y + h + 28) + "'>" + xml_escape(l2) + "</text>\n";
  };
  cell(0, "reference.png", "reference", "path tracer (reference)");
  for (size_t k = 0; k < rows.size(); ++k) cell(int(k) + 1, rows[k].image, line1(rows[k]), line2(rows[k]));
  return svg + "</svg>\n";
}

// The patch methods' precompute at one patch count, made once and shared by their runs (each run's
// precompute time counts the stages it uses): F and the float S, the receivers of both transfers
// (the final gather's and the paper's, the patches), and the compressed S for each order asked.
struct SharedPrecompute {
  Precomputed plain;
  std::shared_ptr<const Precomputed> plain_ptr;
  std::shared_ptr<const FormFactors> f;
  std::shared_ptr<const Transport> t;
  Receivers patch_receivers;
  double t_ff = 0, t_transport = 0, t_receivers = 0, t_receivers_patches = 0;
  std::map<Order, std::pair<CompressedTransport, double>> compressed;  // with the compression's seconds
};

SharedPrecompute shared_precompute(const Scene& scene, const RayScene& rays, const PrecomputeSettings& ps) {
  SharedPrecompute sp;
  auto ff = std::make_shared<FormFactors>();
  auto tt = std::make_shared<Transport>();
  std::map<std::string, double> took;
  PrecomputeHooks hooks;
  hooks.compress = false;  // per order, as the runs ask
  hooks.keep_form_factors = ff.get(), hooks.keep_transport = tt.get();
  hooks.after = [&](const char* stage, double seconds) { took[stage] = seconds; };
  // The patch-transfer rows below take the same S: cast the count S needs when it carries all the
  // indirect light (form_factor_options). The gather rows' images do not change with it (RESULTS.md,
  // "A faster precompute"), but their precompute times include it.
  PrecomputeSettings shared = ps;
  shared.fo.patch_transfer_too = true;
  sp.plain = precompute(scene, rays, shared, hooks);
  sp.plain_ptr = std::make_shared<const Precomputed>(sp.plain);
  sp.f = ff, sp.t = tt;
  sp.t_ff = took["simplify"] + took["form_factors"], sp.t_transport = took["transport"], sp.t_receivers = took["receivers"];
  TransferOptions to = ps.tr;
  to.kind = TransferKind::kPatches;
  auto tp = Clock::now();
  sp.patch_receivers = make_receivers(scene, sp.plain.patches, rays, sp.plain.emitter_irradiance, sp.plain.sky_visibility, to);
  sp.t_receivers_patches = seconds_since(tp);
  return sp;
}

int cmd_compare(int argc, char** argv) {
  std::vector<std::string> lights_args = take_lights(argc, argv);
  std::vector<std::string> allowed = {"out", "reference", "max-spp", "counts", "light", "camera", "fov", "size", "exposure", "tone", "sky", "gl", "quiet", "seed",
                                      "baselines", "image", "direct"};
  const Args args(argc, argv, allowed, {"quiet"});
  // --baselines 0 leaves out the rows marked as baselines (Method::baseline: the per-frame baselines,
  // whose series take a minute).
  const bool baselines = args.integer("baselines", 1, 0, 1) == 1;
  if (args.positional.size() != 1 || !args.has("out")) throw Error("compare needs SCENE --out DIR");
  RenderSettings r = render_settings(args, lights_args);
  if (!args.has("size")) r.width = r.height = 128;
  const uint32_t max_spp = uint32_t(args.integer("max-spp", 4096, 2, 65536));
  const std::vector<uint32_t> counts = patch_counts(args, {500, 1500, 3000});
  const std::string dir = args.options.at("out");
  std::filesystem::create_directories(dir);
  const Scene scene = load_scene(args.positional[0]);
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  const RayScene rays(scene);
  const Camera cam = choose_camera(scene, r, &rays);
  const int w = r.width, h = r.height;
  // What the rows' sweeps (methods/table.hpp) depend on. Distant light (PRT's): no emitters, every
  // light directional.
  SweepContext sc;
  sc.max_spp = max_spp, sc.reference_given = args.has("reference"), sc.seed = r.seed;
  sc.distant_light = std::all_of(lights.begin(), lights.end(), [](const Light& l) { return l.type == Light::Type::kDirectional; });
  for (uint32_t t = 0; t < scene.triangle_count() && sc.distant_light; ++t)
    sc.distant_light = !glm::any(glm::greaterThan(scene.materials[scene.triangle_material[t]].emission, glm::vec3(0.0f)));
  if (!sc.distant_light && !r.quiet) std::printf("compare: no PRT rows (the scene has emitters or lights that are not directional)\n");
  const std::vector<SweepRun> per_frame = sweep_runs(sc, baselines);
  SweepContext at_count = sc;
  at_count.patches = 1;  // the runs per count (their number does not depend on it)
  const size_t per_count = sweep_runs(at_count, baselines).size();
  Progress progress("compare", uint64_t(1 + per_frame.size() + counts.size() * per_count), isatty(2) && !r.quiet);
  // Every image at one exposure: --exposure, else the reference's automatic one (formats/files.hpp).
  Exposure shown{r.exposure, 0.0f};
  auto save = [&](const std::string& name, const std::vector<float>& img) {
    write_image(dir + "/" + name + ".png", w, h, img, shown);
    return name + ".png";
  };

  std::vector<CompareRow> rows;
  auto ctx = gl::create_context(r.backend);
  // Every run is one method of the table drawing whole frames as `radiosity render` draws them,
  // the frame time the median of several (`repeat`) or of one.
  MethodSettings base = method_settings(r, PrecomputeSettings{});
  base.progress = false;
  auto inputs = [&](const Method& m) { return MethodInputs{scene, rays, m.gl ? ctx.get() : nullptr, nullptr, nullptr, nullptr, nullptr}; };

  // The reference: the reference row (the path tracer) at the most samples, or a given image.
  std::vector<float> reference;
  if (args.has("reference")) {
    int rw = 0, rh = 0;
    reference = read_image(args.options.at("reference"), rw, rh);
    if (rw != w || rh != h) throw Error("--reference is " + std::to_string(rw) + "x" + std::to_string(rh) + ", the images are " +
                                        std::to_string(w) + "x" + std::to_string(h) + " (use --size)");
  } else {
    const auto m = std::find_if(methods().begin(), methods().end(), [](const Method& x) { return x.reference; });
    if (m == methods().end()) throw Error("compare needs a reference method in the table");
    MethodSettings ms = base;
    ms.seed = r.seed + 1000;  // independent of the runs below
    reference = m->create(inputs(*m), ms, Parameters({{"spp", std::to_string(max_spp)}}))->render(lights, cam, w, h).image.rgb;
  }
  progress.advance();
  shown = chosen_exposure(r, auto_exposure(reference), reference, true);
  write_image(dir + "/reference.exr", w, h, reference, 0.0f);
  save("reference", reference);

  // `precompute` < 0: the run makes its own, timed by its setup's parts.
  auto add = [&](const SweepRun& sr, const MethodInputs& in, uint32_t patches, double precompute) {
    const Method& m = method_named(sr.method);
    const std::unique_ptr<MethodRun> run = m.create(in, base, Parameters(sr.options));
    Frame frame;
    auto once = [&] { frame = run->render(lights, cam, w, h); };
    double t_frame = 0.0;
    if (sr.repeat) {
      t_frame = median_seconds(once);
    } else {
      once();
      t_frame = frame.times.back().second;
    }
    CompareRow row;
    row.method = sr.method, row.series = sr.series, row.param = sr.param;
    row.patches = patches;
    row.frame_seconds = t_frame;
    row.precompute_seconds = precompute;
    if (precompute < 0.0) {  // the run made its own precompute: its setup's parts
      row.precompute_seconds = 0.0;
      for (const auto& [k, v] : run->setup_seconds) row.precompute_seconds += v;
    }
    for (const auto& [k, v] : run->bytes) row.bytes += v;
    row.error = image_error(frame.image.rgb, reference, w, h);
    row.mean_ratio = mean_ratio(frame.image.rgb, reference);
    std::string image_name = sr.image;
    if (image_name.empty())
      for (char c : sr.series + " " + sr.param) image_name += std::isalnum(static_cast<unsigned char>(c)) ? c : '-';
    row.image = save(image_name, frame.image.rgb);
    rows.push_back(row);
    progress.advance();
  };

  for (const SweepRun& sr : per_frame) {
    const Method& m = method_named(sr.method);
    add(sr, inputs(m), 0, m.setup_is_precompute ? -1.0 : 0.0);
  }

  for (uint32_t budget : counts) {
    PrecomputeSettings ps;
    ps.so.patch_budget = budget;
    ps.so.seed = ps.fo.seed = ps.co.seed = ps.tr.seed = r.seed;
    SharedPrecompute sp = shared_precompute(scene, rays, ps);
    const uint32_t n = uint32_t(sp.plain.patches.size());
    at_count.patches = n;
    for (const SweepRun& sr : sweep_runs(at_count, baselines)) {
      const Method& m = method_named(sr.method);
      MethodInputs in = inputs(m);
      in.precomputed = sp.plain_ptr;
      double t = sp.t_ff + sp.t_receivers;
      if (m.shares == Shares::kFormFactors) in.form_factors = sp.f;
      if (m.shares == Shares::kTransport) in.transport = sp.t, t += sp.t_transport;
      if (m.shares == Shares::kCompressed) {
        // The run's compression and transfer options, read as the command line's are.
        Parameters given(sr.options);
        given.options["patches"] = std::to_string(budget), given.options["seed"] = std::to_string(r.seed);
        const PrecomputeSettings rps = precompute_settings(given);
        const CompressOptions& co = rps.co;
        auto it = sp.compressed.find(co.order);
        if (it == sp.compressed.end()) {
          auto t2 = Clock::now();
          CompressedTransport c = compress(*sp.t, sp.plain.patches, co);
          it = sp.compressed.emplace(co.order, std::make_pair(std::move(c), seconds_since(t2))).first;
        }
        Precomputed d = sp.plain;
        d.transport = it->second.first;
        const bool patch_transfer = rps.tr.kind == TransferKind::kPatches;
        if (patch_transfer) d.receivers = sp.patch_receivers;
        in.precomputed = std::make_shared<const Precomputed>(std::move(d));
        t += sp.t_transport + it->second.second + (patch_transfer ? sp.t_receivers_patches - sp.t_receivers : 0.0);
        SweepRun row_run = sr;
        for (const std::string& k : kPrecomputeOptions) row_run.options.erase(k);  // the precompute's, made here
        add(row_run, in, n, t);
        continue;
      }
      add(sr, in, n, t);
    }
  }

  // RFC 4180: a field with a comma or a quote goes in quotes, its quotes doubled.
  auto field = [](const std::string& v) {
    if (v.find_first_of(",\"\n") == std::string::npos) return v;
    std::string q = "\"";
    for (char c : v) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  std::string csv = "method,series,param,patches,frame_seconds,precompute_seconds,lighting_bytes,error_full,error_blocks,mean_ratio_r,"
                    "mean_ratio_g,mean_ratio_b,image\n";
  for (const CompareRow& row : rows) {
    char line[640];
    std::snprintf(line, sizeof line, "%s,%s,%s,%u,%.6g,%.6g,%.0f,%.6f,%.6f,%.4f,%.4f,%.4f,%s\n", field(row.method).c_str(), field(row.series).c_str(),
                  field(row.param).c_str(), row.patches, row.frame_seconds, row.precompute_seconds, row.bytes, row.error.full, row.error.blocks,
                  row.mean_ratio.x, row.mean_ratio.y, row.mean_ratio.z, field(row.image).c_str());
    csv += line;
  }
  write_text(dir + "/results.csv", csv);
  const std::string title = std::filesystem::path(scene.source).filename().string() + ", " + std::to_string(w) + "x" + std::to_string(h) +
                            ", reference: " + (args.has("reference") ? args.options.at("reference") : "path tracer " + std::to_string(max_spp) + " spp");
  write_text(dir + "/chart.svg", error_chart(rows, title));
  char header[160];
  std::snprintf(header, sizeof header, "Under each image: relative RMSE against the reference in 8 x 8 blocks and at full resolution, time per frame. EV %+.2f%s.",
                shown.ev, shown.white > 0.0f ? ", Reinhard tone curve" : ", linear");
  write_text(dir + "/sheet.svg", contact_sheet(rows, dir, w, h, title + ". " + header));
  bool png = svg_to_png(dir + "/chart.svg", dir + "/chart.png") && svg_to_png(dir + "/sheet.svg", dir + "/sheet.png");
  // The paper's Fig. 7 side by side: each row's picks (methods/table.hpp), in the table's order.
  std::vector<Outcome> all;
  for (const CompareRow& row : rows) all.push_back({row.method, row.series, row.patches, row.frame_seconds, row.error.blocks});
  std::vector<CompareRow> fig;
  std::vector<Outcome> picked;
  for (const Method& m : methods())
    if (m.fig7)
      for (size_t k : m.fig7(all, picked)) fig.push_back(rows[k]), picked.push_back(all[k]);
  if (fig.size() > 1) {
    write_text(dir + "/fig7.svg", contact_sheet(fig, dir, w, h, title + ". " + header));
    png = svg_to_png(dir + "/fig7.svg", dir + "/fig7.png") && png;
  }
  if (!r.quiet)
    std::printf("compare: %zu runs; wrote %s/results.csv, chart.svg%s, sheet.svg%s\n", rows.size(), dir.c_str(), png ? ", chart.png" : "",
                png ? ", sheet.png" : " (install librsvg2-bin for PNG copies)");
  return 0;
}

}  // namespace radiosity::cli
