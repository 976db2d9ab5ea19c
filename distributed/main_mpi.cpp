// main_mpi.cpp - the commands under mpirun (RADIOSITY_MPI builds): `precompute` and `bench
// precompute`, run by every rank with the stages of distributed.hpp. Errors end on every rank: an
// AgreedError is printed once, by rank 0; anything else by the rank that met it, then MPI_Abort.
#include <sched.h>
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "cli/cli.hpp"
#include "distributed/distributed.hpp"
#include "stages/linalg.hpp"
#include "stages/visibility.hpp"
#include "formats/radz.hpp"

namespace radiosity::cli {

namespace {

double mib(double bytes) { return bytes / 1048576.0; }

// Sets the CPU affinity of every thread of this process: TBB's and OpenBLAS's workers keep the
// binding they were started with, and new threads inherit the creating thread's. A thread that
// ended meanwhile (ESRCH) is skipped; cores outside the job's cpuset are dropped by the kernel.
void set_process_affinity(const cpu_set_t& set) {
  std::error_code ec;
  for (const auto& task : std::filesystem::directory_iterator("/proc/self/task", ec))
    sched_setaffinity(pid_t(std::atoi(task.path().filename().c_str())), sizeof set, &set);
}

// The threads this rank runs, TBB's workers and OpenBLAS's alike (the node's cores shared among
// its ranks), and the cores it may run them on (mpirun's binding). While rank 0 works alone
// (dist::run_on_root) its node's other ranks sleep, so run_wide gives it every core of the node;
// unless the count was fixed (bench's --threads).
class RankThreads {
 public:
  RankThreads(int count, bool fixed) : count_(count), fixed_(fixed) {
    if (sched_getaffinity(0, sizeof bound_, &bound_) != 0) CPU_ZERO(&bound_);
    apply(count);
  }
  // At most this many threads in run_wide.
  int wide_count() const { return fixed_ ? count_ : std::max(count_, int(std::thread::hardware_concurrency())); }
  // Runs fn with the node's cores: every thread's affinity widened, TBB's and OpenBLAS's counts
  // raised, all restored afterwards (also when fn throws). fn runs in an explicit task arena: the
  // main thread's implicit one keeps the size TBB gave it at start-up, the rank's binding (one
  // core at np 2), whatever global_control says later.
  void run_wide(const std::function<void()>& fn) {
    if (fixed_) return fn();
    struct Restore {
      RankThreads& t;
      ~Restore() {
        if (CPU_COUNT(&t.bound_) > 0) set_process_affinity(t.bound_);
        t.apply(t.count_);
      }
    } restore{*this};
    cpu_set_t all;
    CPU_ZERO(&all);
    for (int k = 0; k < wide_count() && k < CPU_SETSIZE; ++k) CPU_SET(k, &all);
    if (CPU_COUNT(&bound_) > 0) set_process_affinity(all);
    cpu_set_t now;
    const int usable = sched_getaffinity(0, sizeof now, &now) == 0 ? CPU_COUNT(&now) : count_;
    const int count = std::max(count_, std::min(wide_count(), usable));
    apply(count);
    tbb::task_arena arena(count);
    arena.execute(fn);
  }

 private:
  void apply(int count) {
    // max_allowed_parallelism takes the smallest of the live controls: replace, do not nest.
    control_.reset();
    control_.emplace(tbb::global_control::max_allowed_parallelism, size_t(count));
    linalg::set_threads(count);
  }
  int count_;
  bool fixed_;
  cpu_set_t bound_;
  std::optional<tbb::global_control> control_;
};

// What every rank reads: the options, the scene, its patches, checked to agree across ranks.
struct Prepared {
  PrecomputeSettings ps;
  Scene scene;
  Patches patches;
};

// The ray scene is built here when `rays` holds none (the patches' burial test needs it).
void load_and_simplify(const dist::Grid& g, const std::string& path, Prepared& p, std::unique_ptr<RayScene>& rays, double* seconds_simplify) {
  dist::run_stage(g, "loading the scene", [&] { p.scene = load_scene(path); });
  if (g.rank == 0) print_warnings(p.scene);
  dist::check_same(g, p.scene.source_hash, "the scene files (their hash)");
  dist::check_same(g, make_fingerprint(p.scene, p.ps.so, form_factor_options(p.ps), p.ps.to, p.ps.co, p.ps.tr, 0).settings, "the precompute options");
  if (!rays) dist::run_stage(g, "building the ray scene", [&] { rays = std::make_unique<RayScene>(p.scene); });
  const double t0 = dist::wall_time();
  // As precompute() makes them (radiosity.cpp): simplify, then the buried parts left out.
  dist::run_stage(g, "simplify", [&] {
    p.patches = simplify(p.scene, p.ps.so);
    leave_out_buried(p.patches, *rays, p.ps.so.seed);
  });
  if (seconds_simplify) *seconds_simplify = dist::max_over_ranks(g, dist::wall_time() - t0);
  // Simplification is deterministic, so this fails only when ranks run different binaries or
  // libraries (or read different files under the same hash).
  dist::check_same(g, dist::patch_hash(p.patches), "the patch sets");
}

void check_settings(const PrecomputeSettings& ps) {
  if (!ps.fo.symmetrize) throw Error("the distributed precompute needs symmetrised form factors");
}

void print_estimate(const dist::Grid& g, uint32_t n, const PrecomputeSettings& ps) {
  const dist::MemoryEstimate e = dist::memory_estimate(g, n, ps.to.bounces, ps.co.outliers_for(n));
  const double avail = double(std::min<uint64_t>(dist::memory_per_rank(g), uint64_t(1) << 62));
  if (g.rank == 0)
    std::printf("memory per rank: %u patches on %d ranks (grid %d x %d, blocks %d): form factors %.0f MiB, transport %.0f MiB, "
                "compression %.0f MiB; rank 0 at the end %.0f MiB; %.0f MiB available per rank\n",
                n, g.size, g.nprow, g.npcol, g.nb, mib(double(e.form_factors)), mib(double(e.transport)), mib(double(e.compression)),
                mib(double(e.root)), mib(avail));
  std::fflush(stdout);
}

// dist::compress's on_root: the similarity order on rank 0 with its node's cores.
std::function<void(const std::function<void()>&)> root_runner(const dist::Grid& g, RankThreads& threads) {
  return [&g, &threads](const std::function<void()>& fn) { dist::run_on_root(g, "the similarity order", [&] { threads.run_wide(fn); }); };
}

int mpi_precompute(const dist::Grid& g, RankThreads& threads, int argc, char** argv) {
  std::unique_ptr<Args> args;
  Prepared p;
  std::string out;
  dist::run_stage(g, "reading the options", [&] {
    args = std::make_unique<Args>(argc, argv, kPrecomputeOptions);
    if (args->positional.size() != 2) throw Error("precompute needs SCENE OUT.radz");
    out = args->positional[1];
    if (out.size() < 5 || out.compare(out.size() - 5, 5, ".radz") != 0) throw Error("the output must end in .radz: '" + out + "'");
    p.ps = precompute_settings(*args);
    check_settings(p.ps);
    if (g.rank != 0) p.ps.so.progress = p.ps.co.progress = p.ps.tr.progress = false;
  });
  Stats stats;
  double t_simplify = 0.0;
  std::unique_ptr<RayScene> rays;
  load_and_simplify(g, args->positional[0], p, rays, &t_simplify);
  stats.time("simplify", t_simplify);
  const uint32_t n = uint32_t(p.patches.size());
  print_estimate(g, n, p.ps);
  dist::run_stage(g, "the memory check", [&] { dist::check_memory(g, n, p.ps.to.bounces, p.ps.co.outliers_for(n)); });

  // The collective stages: a failure on one rank inside them ends the job naming the rank and the
  // stage (dist::collective_stage); nothing is written before the last stage, and write_radz
  // replaces the file in one rename, so a failed job leaves the old .radz (or none) in place.
  double t0 = dist::wall_time();
  dist::DistFormFactors ff;
  Precomputed d;
  dist::collective_stage(g, "the form factors", [&] {
    ff = dist::form_factors(g, p.patches, *rays, form_factor_options(p.ps));
    d.emitter_irradiance = dist::direct_from_emitters(g, ff, p.patches);
  });
  stats.time("form_factors", dist::max_over_ranks(g, dist::wall_time() - t0));
  d.sky_visibility = ff.sky;
  t0 = dist::wall_time();
  dist::DistTransport dt;
  dist::collective_stage(g, "the transport", [&] { dt = dist::transport(g, ff, p.patches, p.ps.to); });
  stats.time("transport", dist::max_over_ranks(g, dist::wall_time() - t0));
  ff.f = dist::DistMatrix{};
  t0 = dist::wall_time();
  dist::collective_stage(g, "the compression", [&] { d.transport = dist::compress(g, dt, p.patches, p.ps.to.bounces, p.ps.co, root_runner(g, threads)); });
  stats.time("compress", dist::max_over_ranks(g, dist::wall_time() - t0));

  // The receivers and the file on rank 0 alone (not distributed: RESULTS.md), with its node's cores.
  dist::run_on_root(g, "the receivers and writing", [&] {
    threads.run_wide([&] {
      auto t4 = Clock::now();
      d.patches = std::move(p.patches);
      d.receivers = make_receivers(p.scene, d.patches, *rays, d.emitter_irradiance, d.sky_visibility, p.ps.tr);
      stats.time("receivers", seconds_since(t4));
      d.fingerprint = make_fingerprint(p.scene, p.ps.so, form_factor_options(p.ps), p.ps.to, p.ps.co, p.ps.tr, d.transport.outliers_per_row);
      write_radz(out, d);
    });
  });
  if (g.rank == 0) {
    std::printf("patches %zu, bounces %s, %.3f bits per matrix element, BC1 RMSE %.3f codes, %d ranks\n", d.patches.size(),
                d.transport.bounces ? std::to_string(d.transport.bounces).c_str() : "inf", d.transport.bits_per_element(), d.transport.bc1_rmse,
                g.size);
    std::printf("seconds:");
    for (const auto& [k, v] : stats.seconds) std::printf(" %s %.3f", k.c_str(), v);
    std::printf("\nwrote %s\n", out.c_str());
  }
  return 0;
}

// "" when a and b are the same compressed matrix (every stored array and factor equal, bit for
// bit), else the first thing that differs.
std::string compression_difference(const CompressedTransport& a, const CompressedTransport& b) {
  auto same = [](const auto& x, const auto& y) {
    return x.size() == y.size() && (x.empty() || std::memcmp(x.data(), y.data(), x.size() * sizeof(x[0])) == 0);
  };
  if (a.n != b.n || a.padded != b.padded || a.outliers_per_row != b.outliers_per_row) return "sizes";
  if (std::memcmp(a.max, b.max, sizeof a.max) != 0 || std::memcmp(a.shift, b.shift, sizeof a.shift) != 0) return "the channel maxima";
  if (!same(a.perm, b.perm)) return "the permutation";
  if (!same(a.blocks, b.blocks)) return "the BC1 blocks";
  if (!same(a.row_scale, b.row_scale) || !same(a.column_scale, b.column_scale)) return "the scale factors";
  if (!same(a.outlier_begin, b.outlier_begin) || !same(a.outlier_col, b.outlier_col) || !same(a.outlier_value, b.outlier_value))
    return "the outliers";
  if (a.bc1_rmse != b.bc1_rmse) return "the BC1 error";
  return "";
}

// bench precompute under mpirun: per count, each stage's time (the slowest rank's) and every
// rank's peak resident memory in it.
int mpi_bench_precompute(const dist::Grid& g, RankThreads& threads, const Args& args) {
  Prepared p;
  std::vector<uint32_t> counts;
  dist::run_stage(g, "reading the options", [&] {
    if (args.positional.size() != 1) throw Error("bench precompute needs SCENE");
    counts = patch_counts(args, {4000, 8000, 16000});
    p.ps = precompute_settings(args);
    check_settings(p.ps);
    p.ps.so.progress = p.ps.fo.progress = p.ps.to.progress = p.ps.co.progress = p.ps.tr.progress = false;
  });
  const std::string path = args.positional[0];
  dist::run_stage(g, "loading the scene", [&] { p.scene = load_scene(path); });
  if (g.rank == 0) print_warnings(p.scene);
  std::unique_ptr<RayScene> rays;
  dist::run_stage(g, "building the ray scene", [&] { rays = std::make_unique<RayScene>(p.scene); });
  if (g.rank == 0)
    std::printf("scene %s: %zu triangles; %d ranks (grid %d x %d, blocks %d)\n", path.c_str(), p.scene.triangle_count(), g.size, g.nprow,
                g.npcol, g.nb);
  const char* stages[] = {"simplify", "form_factors", "transport", "compress"};
  const bool check = args.has("check");
  for (uint32_t count : counts) {
    p.ps.so.patch_budget = count;
    std::array<double, 4> t{};
    std::array<std::vector<double>, 4> peak;
    reset_peak_memory();
    load_and_simplify(g, path, p, rays, &t[0]);
    peak[0] = dist::gather_to_root(g, peak_memory_bytes());
    const uint32_t n = uint32_t(p.patches.size());
    print_estimate(g, n, p.ps);
    dist::run_stage(g, "the memory check", [&] { dist::check_memory(g, n, p.ps.to.bounces, p.ps.co.outliers_for(n)); });
    reset_peak_memory();
    double t0 = dist::wall_time();
    dist::DistFormFactors ff = dist::form_factors(g, p.patches, *rays, form_factor_options(p.ps));
    t[1] = dist::max_over_ranks(g, dist::wall_time() - t0);
    peak[1] = dist::gather_to_root(g, peak_memory_bytes());
    reset_peak_memory();
    t0 = dist::wall_time();
    dist::DistTransport dt = dist::transport(g, ff, p.patches, p.ps.to);
    t[2] = dist::max_over_ranks(g, dist::wall_time() - t0);
    peak[2] = dist::gather_to_root(g, peak_memory_bytes());
    const double gflop = dt.gflop;
    ff.f = dist::DistMatrix{};
    // --check: S gathered to rank 0 beside the distributed one (a copy: small scenes only), to
    // compare the distributed compression with compress() of the same S, bit for bit.
    Transport whole;
    if (check) {
      dist::DistTransport copy = dt;
      whole = dist::gather(g, copy, p.ps.to.bounces);
    }
    reset_peak_memory();
    t0 = dist::wall_time();
    // With --check, rounds of 16 KiB: many round boundaries even at a few hundred patches.
    const CompressedTransport c =
        dist::compress(g, dt, p.patches, p.ps.to.bounces, p.ps.co, root_runner(g, threads), check ? size_t(16) << 10 : size_t(16) << 20);
    t[3] = dist::max_over_ranks(g, dist::wall_time() - t0);
    peak[3] = dist::gather_to_root(g, peak_memory_bytes());
    if (check) {
      std::string differ;
      dist::run_on_root(g, "the single-process compression", [&] {
        threads.run_wide([&] { differ = compression_difference(compress(whole, p.patches, p.ps.co), c); });
      });
      if (g.rank == 0) std::printf("check: the distributed compression %s\n", differ.empty() ? "equals compress() of the gathered S, bit for bit" : differ.c_str());
      dist::checkpoint(g, g.rank == 0 && !differ.empty() ? "the distributed compression differs from compress() of the same S: " + differ : "");
    }
    if (g.rank == 0) {
      std::printf("patches %u (budget %u), %d ranks: total %.1f s", n, count, g.size, t[0] + t[1] + t[2] + t[3]);
      for (int k = 0; k < 4; ++k) {
        std::printf(" | %s %.2f s, peak", stages[k], t[k]);
        for (size_t r = 0; r < peak[k].size(); ++r) std::printf("%s%.0f", r ? "/" : " ", mib(peak[k][r]));
        std::printf(" MiB");
      }
      std::printf(" | %.1f GFLOP (%s), %.3f bits/element\n", gflop, p.ps.to.bounces ? "bounce polynomial, block sgemm" : "sweep, float",
                  c.bits_per_element());
      std::fflush(stdout);
    }
  }
  if (g.rank == 0) std::printf("peak memory is per rank, rank 0 first (VmHWM of each stage, reset before it)\n");
  return 0;
}

}  // namespace

int run_mpi(int argc, char** argv) {
  dist::Session session(&argc, &argv);
  dist::Grid g = dist::make_grid();
  // The node's cores shared among its ranks (TBB's workers and OpenBLAS's threads alike), unless
  // bench's --threads says otherwise.
  // mpirun binds each rank to one core when np <= 2 (OpenMPI's default; --bind-to none lifts it):
  // no more threads than the cores this rank may run on.
  cpu_set_t allowed;
  const int cores = sched_getaffinity(0, sizeof allowed, &allowed) == 0 ? CPU_COUNT(&allowed) : int(std::thread::hardware_concurrency());
  int threads = std::max(1, std::min(cores, int(std::thread::hardware_concurrency()) / g.local_size));
  bool fixed = false;
  for (int k = 1; k + 1 < argc; ++k)
    if (std::string(argv[k]) == "--threads") threads = std::max(1, std::atoi(argv[k + 1])), fixed = true;
  RankThreads rank_threads(threads, fixed);
  dist::handle_fatal_signals(g);
  try {
    dist::run_stage(g, "reading RADIOSITY_TEST_FAIL", [&] { g.inject = dist::failure_injection(std::getenv("RADIOSITY_TEST_FAIL")); });
    const std::string cmd = argc >= 2 ? argv[1] : "";
    if (cmd == "precompute") return mpi_precompute(g, rank_threads, argc - 2, argv + 2);
    if (cmd == "bench" && argc >= 3 && std::string(argv[2]) == "precompute") {
      if (g.rank == 0)
        std::printf("%d threads per rank (TBB and OpenBLAS); rank 0 orders the compression and makes the receivers alone with up to %d\n",
                    threads, rank_threads.wide_count());
      std::unique_ptr<Args> args;
      dist::run_stage(g, "reading the options", [&] {
        args = std::make_unique<Args>(argc - 3, argv + 3,
                                      std::vector<std::string>{"patches", "rays", "seed", "threads", "bounces", "preset", "shift", "outliers",
                                                               "order", "encoder", "counts", "transfer", "gather-rays", "gather-subdivision",
                                                               "gather-bounces", "check"},
                                      std::vector<std::string>{"check"});
      });
      return mpi_bench_precompute(g, rank_threads, *args);
    }
    dist::checkpoint(g, "under mpirun only `precompute` and `bench precompute` run (distributed); run '" + cmd + "' without mpirun");
    return 1;
  } catch (const dist::AgreedError& e) {
    if (g.rank == 0) std::fprintf(stderr, "radiosity: error: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    dist::abort_job(g, e.what());
  }
}

}  // namespace radiosity::cli
