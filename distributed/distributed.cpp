// distributed.cpp - the distributed precompute over MPI, BLACS and ScaLAPACK's descriptors (with
// compression.cpp, the only units that use them; mpi.hpp what they share): the process grid,
// checkpoints, the distributed form factors and symmetric transport, the gather (bench precompute --check).
// Compiled only with RADIOSITY_MPI (CMakeLists.txt).
#include "distributed/distributed.hpp"
#include "distributed/mpi.hpp"

#include <sys/resource.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <new>
#include <thread>

#include <unistd.h>

#include "stages/linalg.hpp"
#include "stages/progress.hpp"
#include "stages/visibility.hpp"
#include "stages/simplify.hpp"
#include "stages/form_factors.hpp"
#include "stages/lights.hpp"
#include "stages/transport.hpp"

namespace radiosity::dist {

bool under_mpirun() {
  return std::getenv("OMPI_COMM_WORLD_SIZE") || std::getenv("PMI_SIZE") || std::getenv("PMIX_RANK");
}

Session::Session(int* argc, char*** argv) {
  int provided = 0;
  // Only the main thread calls MPI; TBB's workers shoot rays and fill local blocks between calls.
  MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
}
Session::~Session() { MPI_Finalize(); }

Grid make_grid(int nb) {
  Grid g;
  g.context = std::make_shared<Context>();
  Context& c = *g.context;
  MPI_Comm_dup(MPI_COMM_WORLD, &c.world);
  MPI_Comm_rank(c.world, &g.rank);
  MPI_Comm_size(c.world, &g.size);
  // As square as the count allows: the panel broadcasts' traffic per rank falls as 1/sqrt(P) on a square
  // grid; a prime count (3) gets a row of ranks, 1 x P, each block column on one rank (P x 1 and
  // 1 x P measured alike at np 2 here, within the load's noise: RESULTS.md).
  g.nprow = 1;
  for (int q = 1; q * q <= g.size; ++q)
    if (g.size % q == 0) g.nprow = q;
  g.npcol = g.size / g.nprow;
  g.nb = nb;
  c.blacs = Csys2blacs_handle(c.world);
  Cblacs_gridinit(&c.blacs, "Row", g.nprow, g.npcol);
  int pr = 0, pc = 0;
  Cblacs_gridinfo(c.blacs, &pr, &pc, &g.myrow, &g.mycol);
  assert(pr == g.nprow && pc == g.npcol);
  // "Row" order: rank = myrow * npcol + mycol. The row communicator's ranks are the process columns,
  // the column communicator's the process rows.
  MPI_Comm_split(c.world, g.myrow, g.mycol, &c.row);
  MPI_Comm_split(c.world, g.mycol, g.myrow, &c.col);
  if (const char* local = std::getenv("OMPI_COMM_WORLD_LOCAL_SIZE")) g.local_size = std::max(1, std::atoi(local));
  return g;
}

// ---------------------------------------------------------------------------------------------
// Failures
// ---------------------------------------------------------------------------------------------

void checkpoint(const Grid& g, const std::string& error) {
  const MPI_Comm world = g.context->world;
  const int failed = error.empty() ? 0 : 1;
  int failures = 0;
  MPI_Allreduce(&failed, &failures, 1, MPI_INT, MPI_SUM, world);
  if (failures == 0) return;
  const int candidate = failed ? g.rank : g.size;
  int first = g.size;
  MPI_Allreduce(&candidate, &first, 1, MPI_INT, MPI_MIN, world);
  std::string message = error;
  int length = int(message.size());
  MPI_Bcast(&length, 1, MPI_INT, first, world);
  message.resize(size_t(length));
  MPI_Bcast(message.data(), length, MPI_CHAR, first, world);
  // The rank is named when only some ranks failed (a file one rank cannot read, its memory).
  throw AgreedError(failures < g.size ? "rank " + std::to_string(first) + ": " + message : message);
}

namespace {
// fn's exception as this rank's error ("" = none).
std::string error_of(const std::string& stage, const std::function<void()>& fn) {
  try {
    fn();
  } catch (const std::bad_alloc&) {
    return "out of memory in " + stage + "; use fewer --patches or more ranks";
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}
}  // namespace

FailureInjection failure_injection(const char* value) {
  FailureInjection f;
  if (!value || !*value) return f;
  const std::string v = value;
  const size_t a = v.find(':'), b = v.rfind(':');
  const std::string rank = a == std::string::npos ? "" : v.substr(0, a);
  if (a == b || rank.empty() || rank.find_first_not_of("0123456789") != std::string::npos || rank.size() > 6)
    throw Error("RADIOSITY_TEST_FAIL must be RANK:STAGE:KIND (KIND oom, crash or kill), not '" + v + "'");
  f.rank = std::stoi(rank);
  f.stage = v.substr(a + 1, b - a - 1);
  f.kind = v.substr(b + 1);
  if (f.stage.empty() || (f.kind != "oom" && f.kind != "crash" && f.kind != "kill"))
    throw Error("RADIOSITY_TEST_FAIL must be RANK:STAGE:KIND (KIND oom, crash or kill), not '" + v + "'");
  return f;
}

namespace {

// What a fatal signal's handler prints, made before the signal (a handler may only write(2)):
// "radiosity: error: rank R: " and " in STAGE\n". The one piece of process-wide state here, as a
// signal handler needs it; the stages know nothing of it.
char g_signal_prefix[64] = "radiosity: error: ";
char g_signal_stage[256] = " before the first stage\n";

const char* signal_text(int sig) {
  switch (sig) {
    case SIGSEGV: return "SIGSEGV (a fault)";
    case SIGBUS: return "SIGBUS (a bus error)";
    case SIGFPE: return "SIGFPE (an arithmetic fault)";
    case SIGILL: return "SIGILL (an illegal instruction)";
    case SIGABRT: return "SIGABRT (an abort)";
  }
  return "a fatal signal";
}

void write_all(const char* s) {
  size_t left = std::strlen(s);
  while (left > 0) {
    const ssize_t w = ::write(STDERR_FILENO, s, left);
    if (w <= 0) return;
    s += w, left -= size_t(w);
  }
}

extern "C" void on_fatal_signal(int sig) {
  write_all(g_signal_prefix);
  write_all(signal_text(sig));
  write_all(g_signal_stage);
  std::signal(sig, SIG_DFL);
  std::raise(sig);
}

}  // namespace

void handle_fatal_signals(const Grid& g) {
  std::snprintf(g_signal_prefix, sizeof g_signal_prefix, "radiosity: error: rank %d: ", g.rank);
  for (int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) std::signal(sig, on_fatal_signal);
}

void enter_stage(const Grid& g, const std::string& stage) {
  std::snprintf(g_signal_stage, sizeof g_signal_stage, " in %s\n", stage.c_str());
  if (g.inject.rank != g.rank || g.inject.stage != stage) return;
  if (g.inject.kind == "oom") throw std::bad_alloc();
  std::raise(g.inject.kind == "crash" ? SIGSEGV : SIGKILL);
}

void run_stage(const Grid& g, const std::string& stage, const std::function<void()>& fn) {
  checkpoint(g, error_of(stage, [&] {
    enter_stage(g, stage);
    fn();
  }));
}

void collective_stage(const Grid& g, const std::string& stage, const std::function<void()>& fn) {
  try {
    enter_stage(g, stage);
    fn();
  } catch (const AgreedError&) {
    throw;
  } catch (const std::bad_alloc&) {
    abort_job(g, "out of memory in " + stage + "; use fewer --patches or more ranks");
  } catch (const std::exception& e) {
    abort_job(g, "in " + stage + ": " + e.what());
  }
}

void run_on_root(const Grid& g, const std::string& stage, const std::function<void()>& fn) {
  std::string error = error_of(stage, [&] { enter_stage(g, stage); });
  if (g.rank == 0 && error.empty()) error = error_of(stage, fn);
  // A blocking collective would keep the waiting ranks busy (polling, or sched_yield with
  // mpi_yield_when_idle) on the cores rank 0's extra threads now use: they test a non-blocking
  // barrier and sleep a millisecond in between.
  MPI_Request request;
  MPI_Ibarrier(g.context->world, &request);
  if (g.rank == 0) {
    MPI_Wait(&request, MPI_STATUS_IGNORE);
  } else {
    int done = 0;
    for (MPI_Test(&request, &done, MPI_STATUS_IGNORE); !done; MPI_Test(&request, &done, MPI_STATUS_IGNORE))
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  checkpoint(g, error);
}

void abort_job(const Grid& g, const std::string& message) {
  std::fprintf(stderr, "radiosity: error: rank %d: %s\n", g.rank, message.c_str());
  std::fflush(stderr);
  MPI_Abort(g.context ? g.context->world : MPI_COMM_WORLD, 1);
  std::abort();  // MPI_Abort does not return
}

namespace {

struct Fnv {
  uint64_t h = 0xcbf29ce484222325ull;
  template <class T>
  void add(const std::vector<T>& v) {
    const uint64_t size = v.size();
    bytes(&size, sizeof size);
    bytes(v.data(), v.size() * sizeof(T));
  }
  void bytes(const void* p, size_t count) {
    for (size_t k = 0; k < count; ++k) h = (h ^ static_cast<const uint8_t*>(p)[k]) * 0x100000001b3ull;
  }
};

// Sums a vector over all ranks, the same bits on every rank: reduced at rank 0, then broadcast
// (MPI_Allreduce may round differently on different ranks, and every rank must take the same
// Sinkhorn steps).
void sum_all(const Grid& g, std::vector<double>& v) {
  const MPI_Comm world = g.context->world;
  if (g.rank == 0) MPI_Reduce(MPI_IN_PLACE, v.data(), int(v.size()), MPI_DOUBLE, MPI_SUM, 0, world);
  else MPI_Reduce(v.data(), nullptr, int(v.size()), MPI_DOUBLE, MPI_SUM, 0, world);
  MPI_Bcast(v.data(), int(v.size()), MPI_DOUBLE, 0, world);
}


// Each row's total of its parts (n rows of `blocks` parts, each part made on one rank alone, zero
// on the others, so that their sum over the ranks is exact), the parts in block order, as
// blocked_sum and diagonal_sum add them on one process; the same bits on every rank.
std::vector<double> blocked_totals(const Grid& g, std::vector<double>& parts, uint32_t blocks) {
  const MPI_Comm world = g.context->world;
  const size_t n = parts.size() / blocks;
  if (g.rank == 0) MPI_Reduce(MPI_IN_PLACE, parts.data(), int(parts.size()), MPI_DOUBLE, MPI_SUM, 0, world);
  else MPI_Reduce(parts.data(), nullptr, int(parts.size()), MPI_DOUBLE, MPI_SUM, 0, world);
  std::vector<double> total(n, 0.0);
  if (g.rank == 0)
    for (size_t i = 0; i < n; ++i) total[i] = diagonal_sum(&parts[i * blocks], blocks);
  MPI_Bcast(total.data(), int(n), MPI_DOUBLE, 0, world);
  return total;
}

DistMatrix make_matrix(const Grid& g, uint32_t m, uint32_t n) {
  DistMatrix d;
  d.m = m, d.n = n;
  d.local_rows = local_count(m, g.nb, g.myrow, g.nprow);
  d.local_cols = local_count(n, g.nb, g.mycol, g.npcol);
  const int mm = int(m), nn = int(n), zero = 0, lld = std::max(1, d.local_rows);
  int info = 0;
  descinit_(d.desc, &mm, &nn, &g.nb, &g.nb, &zero, &zero, &g.context->blacs, &lld, &info);
  // A refused descriptor is a size this code did not foresee: an error in every build, not an assert.
  if (info != 0) throw Error("ScaLAPACK refused the descriptor of a " + std::to_string(m) + " x " + std::to_string(n) + " matrix (descinit_ info " + std::to_string(info) + ")");
  d.a.assign(d.local_elements(), 0.0f);
  return d;
}

// Global row and column indices of this rank's local rows and columns.
std::vector<uint32_t> local_rows(const Grid& g, const DistMatrix& d) {
  std::vector<uint32_t> r(size_t(d.local_rows));
  for (int l = 0; l < d.local_rows; ++l) r[size_t(l)] = to_global(uint32_t(l), g.nb, g.myrow, g.nprow);
  return r;
}
std::vector<uint32_t> local_cols(const Grid& g, const DistMatrix& d) {
  std::vector<uint32_t> c(size_t(d.local_cols));
  for (int l = 0; l < d.local_cols; ++l) c[size_t(l)] = to_global(uint32_t(l), g.nb, g.mycol, g.npcol);
  return c;
}

// Row src_rows[k] of src into row dst_rows[k] of dst, for every k (both n columns wide, so that a
// column's pieces stay in their process column): one all-to-all in each column communicator.
void copy_rows(const Grid& g, const DistMatrix& src, std::span<const uint32_t> src_rows, DistMatrix& dst,
               std::span<const uint32_t> dst_rows) {
  assert(src.n == dst.n && src_rows.size() == dst_rows.size());
  const int lc = src.local_cols;
  std::vector<std::vector<float>> out(size_t(g.nprow));
  for (size_t k = 0; k < src_rows.size(); ++k) {
    if (owner(src_rows[k], g.nb, g.nprow) != g.myrow) continue;
    const uint32_t li = to_local(src_rows[k], g.nb, g.nprow);
    std::vector<float>& o = out[size_t(owner(dst_rows[k], g.nb, g.nprow))];
    for (int lj = 0; lj < lc; ++lj) o.push_back(src.a[size_t(lj) * size_t(src.local_rows) + li]);
  }
  std::vector<int> send_counts(size_t(g.nprow)), send_offsets(size_t(g.nprow)), recv_counts(size_t(g.nprow), 0),
      recv_offsets(size_t(g.nprow));
  std::vector<float> send;
  for (int p = 0; p < g.nprow; ++p) {
    send_offsets[size_t(p)] = int(send.size());
    send_counts[size_t(p)] = int(out[size_t(p)].size());
    send.insert(send.end(), out[size_t(p)].begin(), out[size_t(p)].end());
  }
  for (size_t k = 0; k < src_rows.size(); ++k)
    if (owner(dst_rows[k], g.nb, g.nprow) == g.myrow) recv_counts[size_t(owner(src_rows[k], g.nb, g.nprow))] += lc;
  int total = 0;
  for (int p = 0; p < g.nprow; ++p) recv_offsets[size_t(p)] = total, total += recv_counts[size_t(p)];
  std::vector<float> recv(static_cast<size_t>(total));
  MPI_Alltoallv(send.data(), send_counts.data(), send_offsets.data(), MPI_FLOAT, recv.data(), recv_counts.data(),
                recv_offsets.data(), MPI_FLOAT, g.context->col);
  std::vector<int> at = recv_offsets;
  for (size_t k = 0; k < src_rows.size(); ++k) {
    if (owner(dst_rows[k], g.nb, g.nprow) != g.myrow) continue;
    const uint32_t li = to_local(dst_rows[k], g.nb, g.nprow);
    int& from = at[size_t(owner(src_rows[k], g.nb, g.nprow))];
    for (int lj = 0; lj < lc; ++lj) dst.a[size_t(lj) * size_t(dst.local_rows) + li] = recv[size_t(from++)];
  }
}


// Replaces every off-diagonal element (r, c) of the square distributed matrix s, in the strictly
// upper triangle only when `upper_only`, by update(r, c, s(r, c), s(c, r)), both values as they were
// before any update: in place, the mirror values coming block by block from the rank that holds the
// mirror block (one all-to-all per block column of the lower triangle, carrying its blocks and,
// unless upper_only, their mirrors), the diagonal blocks on their own rank. Buffers of one block
// column, so no second matrix (PBLAS pstran would need one: a whole local copy on every rank).
template <class Update>
void update_with_mirror(const Grid& g, DistMatrix& s, bool upper_only, Update update) {
  const uint32_t n = s.n, nb = uint32_t(g.nb), blocks = (n + nb - 1) / nb;
  const size_t lr = size_t(s.local_rows);
  auto rank_of = [&](uint32_t bi, uint32_t bj) { return Cblacs_pnum(g.context->blacs, int(bi % uint32_t(g.nprow)), int(bj % uint32_t(g.npcol))); };
  auto mine = [&](uint32_t bi, uint32_t bj) { return int(bi % uint32_t(g.nprow)) == g.myrow && int(bj % uint32_t(g.npcol)) == g.mycol; };
  auto size_of = [&](uint32_t b) { return std::min(nb, n - b * nb); };
  // Block (bi, bj) of this rank: its first element; the block's columns are lr apart.
  auto base = [&](uint32_t bi, uint32_t bj) {
    return s.a.data() + size_t(to_local(bj * nb, g.nb, g.npcol)) * lr + to_local(bi * nb, g.nb, g.nprow);
  };
  // Block (bi, bj)'s values in the order of its mirror's local storage: dst[ii size(bj) + jj] =
  // s(bi nb + ii, bj nb + jj) (read down the block's columns).
  auto pack = [&](uint32_t bi, uint32_t bj, float* dst) {
    const float* b = base(bi, bj);
    const uint32_t si = size_of(bi), sj = size_of(bj);
    for (uint32_t jj = 0; jj < sj; ++jj)
      for (uint32_t ii = 0; ii < si; ++ii) dst[size_t(ii) * sj + jj] = b[size_t(jj) * lr + ii];
  };
  // Block (br, bc) updated from the packed values of its mirror (bc, br), which are in its order.
  auto apply = [&](uint32_t br, uint32_t bc, const float* mirror) {
    float* b = base(br, bc);
    const uint32_t sr = size_of(br), sc = size_of(bc);
    for (uint32_t cc = 0; cc < sc; ++cc)
      for (uint32_t rr = 0; rr < sr; ++rr) {
        float& v = b[size_t(cc) * lr + rr];
        v = update(br * nb + rr, bc * nb + cc, v, mirror[size_t(cc) * sr + rr]);
      }
  };
  // The diagonal blocks: both halves on one rank, a copy of the block for the values before.
  tbb::parallel_for(uint32_t(0), blocks, [&](uint32_t d) {
    if (!mine(d, d)) return;
    const uint32_t m = size_of(d);
    std::vector<float> before(size_t(m) * m);  // before[i m + j] = s(d nb + i, d nb + j)
    pack(d, d, before.data());
    float* b = base(d, d);
    for (uint32_t c = 0; c < m; ++c)
      for (uint32_t r = 0; r < (upper_only ? c : m); ++r) {
        if (r == c) continue;
        float& v = b[size_t(c) * lr + r];
        v = update(d * nb + r, d * nb + c, v, before[size_t(c) * m + r]);
      }
  });
  // The off-diagonal pairs, a block column bj of the lower triangle at a time: for each bi > bj in
  // turn, the lower block (bi, bj) to the rank of (bj, bi), then (unless upper_only) the upper block
  // (bj, bi) to the rank of (bi, bj); each receiver reads in that order. Packing and updating run
  // in parallel over the blocks, each at its offset in the one send or receive buffer.
  const size_t procs = size_t(g.size);
  struct Piece { uint32_t bi, bj; size_t at; };
  std::vector<int> send_counts(procs), send_offsets(procs), recv_counts(procs), recv_offsets(procs);
  for (uint32_t bj = 0; bj + 1 < blocks; ++bj) {
    std::vector<Piece> sends, receives;  // block (bi, bj), at its place in its rank's part of the buffer
    std::vector<int> send_rank, recv_rank;
    std::fill(send_counts.begin(), send_counts.end(), 0);
    std::fill(recv_counts.begin(), recv_counts.end(), 0);
    auto add = [](std::vector<Piece>& list, std::vector<int>& ranks, std::vector<int>& counts, uint32_t bi, uint32_t bj, int rank, int area) {
      list.push_back({bi, bj, size_t(counts[size_t(rank)])});
      ranks.push_back(rank);
      counts[size_t(rank)] += area;
    };
    for (uint32_t bi = bj + 1; bi < blocks; ++bi) {
      const int area = int(size_of(bi) * size_of(bj));
      if (mine(bi, bj)) add(sends, send_rank, send_counts, bi, bj, rank_of(bj, bi), area);
      if (!upper_only && mine(bj, bi)) add(sends, send_rank, send_counts, bj, bi, rank_of(bi, bj), area);
      if (mine(bj, bi)) add(receives, recv_rank, recv_counts, bj, bi, rank_of(bi, bj), area);
      if (!upper_only && mine(bi, bj)) add(receives, recv_rank, recv_counts, bi, bj, rank_of(bj, bi), area);
    }
    int send_total = 0, recv_total = 0;
    for (size_t r = 0; r < procs; ++r) {
      send_offsets[r] = send_total, send_total += send_counts[r];
      recv_offsets[r] = recv_total, recv_total += recv_counts[r];
    }
    std::vector<float> send(static_cast<size_t>(send_total)), recv(static_cast<size_t>(recv_total));
    tbb::parallel_for(size_t(0), sends.size(), [&](size_t k) {
      pack(sends[k].bi, sends[k].bj, &send[size_t(send_offsets[size_t(send_rank[k])]) + sends[k].at]);
    });
    MPI_Alltoallv(send.data(), send_counts.data(), send_offsets.data(), MPI_FLOAT, recv.data(), recv_counts.data(), recv_offsets.data(),
                  MPI_FLOAT, g.context->world);
    tbb::parallel_for(size_t(0), receives.size(), [&](size_t k) {
      apply(receives[k].bi, receives[k].bj, &recv[size_t(recv_offsets[size_t(recv_rank[k])]) + receives[k].at]);
    });
  }
}


}  // namespace

void check_same(const Grid& g, uint64_t value, const std::string& what) {
  std::vector<uint64_t> all(size_t(g.size));
  MPI_Allgather(&value, 1, MPI_UINT64_T, all.data(), 1, MPI_UINT64_T, g.context->world);
  std::string differ;
  for (int r = 1; r < g.size; ++r)
    if (all[size_t(r)] != all[0]) differ += (differ.empty() ? "" : ", ") + std::to_string(r);
  if (!differ.empty())
    throw AgreedError(what + " differ between ranks: rank(s) " + differ + " disagree with rank 0; every rank must read the same files with the same options");
}

uint64_t patch_hash(const Patches& p) {
  Fnv h;
  h.bytes(&p.grid.origin, sizeof p.grid.origin), h.bytes(&p.grid.cell, sizeof p.grid.cell), h.bytes(&p.grid.dims, sizeof p.grid.dims);
  h.add(p.center), h.add(p.normal), h.add(p.area), h.add(p.albedo), h.add(p.emission), h.add(p.voxel);
  h.add(p.fan_begin), h.add(p.fan_a), h.add(p.fan_b), h.add(p.fan_c), h.add(p.fan_triangle), h.add(p.fan_cdf);
  h.add(p.sample_begin), h.add(p.sample_point), h.add(p.sample_normal);
  h.add(p.pieces.begin), h.add(p.pieces.voxel), h.add(p.pieces.element), h.add(p.pieces.cut), h.add(p.pieces.cut_first),
      h.add(p.pieces.cut_count), h.add(p.pieces.cut_sides), h.add(p.pieces.cut_plane);
  return h.h;
}

std::vector<double> gather_to_root(const Grid& g, double value) {
  std::vector<double> all(g.rank == 0 ? size_t(g.size) : 0);
  MPI_Gather(&value, 1, MPI_DOUBLE, all.data(), 1, MPI_DOUBLE, 0, g.context->world);
  return all;
}

double wall_time() { return MPI_Wtime(); }

double max_over_ranks(const Grid& g, double value) {
  double out = value;
  MPI_Allreduce(&value, &out, 1, MPI_DOUBLE, MPI_MAX, g.context->world);
  return out;
}

MemoryEstimate memory_estimate(const Grid& g, uint32_t n, uint32_t bounces, uint32_t outliers_per_row) {
  // Rank (0, 0) holds the most: numroc gives the first processes the extra block.
  const uint64_t local = uint64_t(local_count(n, g.nb, 0, g.nprow)) * uint64_t(local_count(n, g.nb, 0, g.npcol));
  MemoryEstimate e;
  e.local_elements = local;
  // F, and the shot rows' buffers (192 MiB at most) or two of update_with_mirror's block columns.
  e.form_factors = local * 4 + std::min<uint64_t>(std::max<uint64_t>(uint64_t(192) << 20, uint64_t(16) * n * uint64_t(g.nb)), local * 4);
  // F and S (3 channels; the exact solve sweeps M in S's storage and mirrors it in place), or the
  // bounce polynomial's A, A^m and a product beside them. The sweep's cross (2 n nb floats) or
  // SUMMA's panels, update_with_mirror's block column and the rows of zero albedo (|Z| x n) are small beside them.
  e.transport = local * (4 + 12 + (bounces <= 1 ? 0 : 12));
  // compress (distributed): while channel c moves to whole rows, channels c.. of S and the rows of
  // channels ..c (this rank's rows are about its local elements / n), then the rows beside their
  // codes (3 floats and 3 bytes), the outliers (16 bytes each) throughout; the row exchange's
  // round buffers, 3 x 16 MiB (the block rows' rounds come once S's rows are freed).
  const uint64_t rows = uint64_t(local_count(n, g.nb, 0, g.nprow) + g.npcol - 1) / uint64_t(g.npcol);
  const uint64_t outliers = rows * outliers_per_row * 16;
  const uint64_t row_elements = rows * n;
  e.compression = std::max(4 * std::max(3 * local + row_elements, local + 3 * row_elements), row_elements * 15) + outliers +
                  std::min<uint64_t>(uint64_t(48) << 20, local * 12);
  const uint64_t blocks = uint64_t((n + 3) / 4) * ((n + 3) / 4) * 8;
  e.root = blocks + blocks / uint64_t(g.size) + uint64_t(n) * outliers_per_row * 32;
  return e;
}

uint64_t memory_per_rank(const Grid& g) {
  return available_memory_bytes(uint32_t(g.local_size));
}

void check_memory(const Grid& g, uint32_t n, uint32_t bounces, uint32_t outliers_per_row) {
  const MemoryEstimate e = memory_estimate(g, n, bounces, outliers_per_row);
  uint64_t need = e.form_factors;
  std::string stage = "the form factors";
  if (e.transport > need) need = e.transport, stage = "the transport";
  if (e.compression > need) need = e.compression, stage = "the compression";
  if (g.rank == 0 && e.root > need) need = e.root, stage = "the compressed matrix on rank 0";
  const uint64_t avail = memory_per_rank(g);
  if (need > avail)
    throw Error("the distributed precompute needs " + mib(need) + " on this rank at its peak (" + stage + ", " + std::to_string(n) + " patches on " +
                std::to_string(g.size) + " ranks) but only " + mib(avail) + " are available (memory shared by " + std::to_string(g.local_size) +
                " ranks on this node, or ulimit -v); use fewer --patches or more ranks");
}

// ---------------------------------------------------------------------------------------------
// Form factors
// ---------------------------------------------------------------------------------------------

DistFormFactors form_factors(const Grid& g, const Patches& patches, const RayScene& rays, const FormFactorOptions& options) {
  const uint32_t n = uint32_t(patches.size());
  assert(n > 0);
  DistFormFactors out;
  const MemoryEstimate est = memory_estimate(g, n, 0, 0);  // the form factors' share depends on neither
  {
    std::string error;
    const uint64_t avail = memory_per_rank(g);
    if (est.form_factors > avail)
      error = "the form factors need " + mib(est.form_factors) + " per rank (" + std::to_string(n) + " patches on " + std::to_string(g.size) +
              " ranks) but only " + mib(avail) + " are available; use fewer --patches or more ranks";
    else
      try {
        out.f = make_matrix(g, n, n);
      } catch (const std::bad_alloc&) {
        error = "out of memory in the form factors allocating " + mib(est.local_elements * 4) + "; use fewer --patches or more ranks";
      }
    checkpoint(g, error);
  }
  out.sky.assign(n, 0.0f);
  DistMatrix& f = out.f;
  const size_t lr = size_t(f.local_rows);

  // Who shoots row i: the ranks of i's process row take its local rows in turns of 16, so every
  // rank shoots about n / P rows (finer than the nb-row blocks, whose count need not divide evenly)
  // and sends each row's pieces only within its process row.
  const int nb = g.nb;
  auto shooter = [&](uint32_t i) { return int((to_local(i, nb, g.nprow) / 16u) % uint32_t(g.npcol)); };
  std::vector<std::vector<uint32_t>> shot(size_t(g.npcol));  // rows shot by (myrow, pc), ascending
  for (uint32_t i = 0; i < n; ++i)
    if (owner(i, nb, g.nprow) == g.myrow) shot[size_t(shooter(i))].push_back(i);
  std::vector<std::vector<uint32_t>> columns(size_t(g.npcol));  // global columns held by (myrow, pc)
  for (uint32_t j = 0; j < n; ++j) columns[size_t(owner(j, nb, g.npcol))].push_back(j);
  // Rows per round: a buffer of at most 64 MiB of full rows.
  const size_t batch = std::clamp<size_t>((size_t(1) << 24) / n, 1, 512);
  size_t rounds = 0;
  for (const auto& s : shot) rounds = std::max(rounds, (s.size() + batch - 1) / batch);

  const uint32_t s = form_factor_strata(n, options);
  out.rays = uint64_t(s) * s * n;
  tbb::enumerable_thread_specific<FormFactorScratch> scratch;
  std::atomic<uint64_t> back{0};
  Progress progress("form factors", shot[size_t(g.mycol)].size(), options.progress && g.rank == 0);
  std::vector<float> rows(batch * n), send, recv;
  std::vector<int> send_counts(size_t(g.npcol)), send_offsets(size_t(g.npcol)), recv_counts(size_t(g.npcol)),
      recv_offsets(size_t(g.npcol));
  const std::vector<uint32_t>& mine = shot[size_t(g.mycol)];
  for (size_t round = 0; round < rounds; ++round) {
    const size_t first = std::min(mine.size(), round * batch), last = std::min(mine.size(), first + batch);
    tbb::parallel_for(tbb::blocked_range<size_t>(first, last, 1), [&](const tbb::blocked_range<size_t>& r) {
      FormFactorScratch& sc = scratch.local();
      for (size_t k = r.begin(); k != r.end(); ++k) {
        const uint32_t i = mine[k];
        back += form_factor_row(patches, rays, i, s, options.seed, sc, &rows[(k - first) * n], &out.sky[i]);
        progress.advance();
      }
    });
    // Row k's columns held by process column pc go to pc, rows in order.
    send.clear();
    for (int pc = 0; pc < g.npcol; ++pc) {
      send_offsets[size_t(pc)] = int(send.size());
      for (size_t k = first; k < last; ++k)
        for (uint32_t j : columns[size_t(pc)]) send.push_back(rows[(k - first) * n + j]);
      send_counts[size_t(pc)] = int(send.size()) - send_offsets[size_t(pc)];
    }
    int total = 0;
    for (int pc = 0; pc < g.npcol; ++pc) {
      const auto& theirs = shot[size_t(pc)];
      const size_t a = std::min(theirs.size(), round * batch), b = std::min(theirs.size(), a + batch);
      recv_offsets[size_t(pc)] = total;
      recv_counts[size_t(pc)] = int((b - a) * size_t(f.local_cols));
      total += recv_counts[size_t(pc)];
    }
    recv.resize(size_t(total));
    MPI_Alltoallv(send.data(), send_counts.data(), send_offsets.data(), MPI_FLOAT, recv.data(), recv_counts.data(),
                  recv_offsets.data(), MPI_FLOAT, g.context->row);
    for (int pc = 0; pc < g.npcol; ++pc) {
      const auto& theirs = shot[size_t(pc)];
      const size_t a = std::min(theirs.size(), round * batch), b = std::min(theirs.size(), a + batch);
      size_t at = size_t(recv_offsets[size_t(pc)]);
      for (size_t k = a; k < b; ++k) {
        const size_t li = to_local(theirs[k], nb, g.nprow);
        for (int lj = 0; lj < f.local_cols; ++lj) f.a[size_t(lj) * lr + li] = recv[at++];
      }
    }
  }
  std::vector<float>().swap(rows);
  std::vector<float>().swap(send);
  std::vector<float>().swap(recv);
  // Each sky fraction was set by one rank, zero elsewhere: the sum is exact.
  MPI_Allreduce(MPI_IN_PLACE, out.sky.data(), int(n), MPI_FLOAT, MPI_SUM, g.context->world);
  uint64_t nback = back;
  MPI_Allreduce(&nback, &out.rays_back, 1, MPI_UINT64_T, MPI_SUM, g.context->world);

  // Reciprocity, as form_factors (stages/form_factors.cpp) does it on one process.
  const std::vector<uint32_t> gi = local_rows(g, f), gj = local_cols(g, f);
  // Row sums in the single process's order (blocked_sum, stages/form_factors.hpp): each rank the
  // parts of its blocks of kSumBlock columns (within one nb-block, so on one rank), then each
  // row's parts in block order (blocked_totals).
  assert(nb % int(kSumBlock) == 0);
  const uint32_t sum_blocks = (n + kSumBlock - 1) / kSumBlock;
  auto partial_row_sums = [&](auto&& value) {
    std::vector<double> parts(size_t(n) * sum_blocks, 0.0);
    // One task per kSumBlock local columns (one global block: nb is a multiple of it), each
    // writing its block's parts alone, columns left to right.
    const int groups = (f.local_cols + int(kSumBlock) - 1) / int(kSumBlock);
    tbb::parallel_for(0, groups, [&](int group) {
      for (int lj = group * int(kSumBlock); lj < std::min(f.local_cols, (group + 1) * int(kSumBlock)); ++lj) {
        const uint32_t block = gj[size_t(lj)] / kSumBlock;
        for (size_t li = 0; li < lr; ++li) parts[size_t(gi[li]) * sum_blocks + block] += value(li, lj);
      }
    });
    return blocked_totals(g, parts, sum_blocks);
  };
  const std::vector<double> row_sum = partial_row_sums([&](size_t li, int lj) { return double(f.a[size_t(lj) * lr + li]); });
  {
    // G_ij = (A_i F_ij + A_j F_ji) / 2 with F_ji from the mirror block's rank, then F_ij = G / A_i.
    update_with_mirror(g, f, false, [&](uint32_t i, uint32_t j, float fij, float fji) {
      const double gg = 0.5 * (double(patches.area[i]) * fij + double(patches.area[j]) * fji);
      return float(gg / patches.area[i]);
    });
  }
  // The symmetric Sinkhorn-Knopp scaling x_i x_j F_ij back to the row sums (Knight 2008), as form_factors.
  std::vector<double> x(n, 1.0);
  for (int iter = 0; iter < 100; ++iter) {
    const std::vector<double> fx = partial_row_sums([&](size_t li, int lj) { return double(f.a[size_t(lj) * lr + li]) * x[gj[size_t(lj)]]; });
    if (sinkhorn_step(x, fx, row_sum) < 1e-5) break;
  }
  tbb::parallel_for(0, f.local_cols, [&](int lj) {
    const uint32_t j = gj[size_t(lj)];
    for (size_t li = 0; li < lr; ++li) {
      float& v = f.a[size_t(lj) * lr + li];
      v = float(x[gi[li]] * x[j] * v);
    }
  });
  const std::vector<double> sums = partial_row_sums([&](size_t li, int lj) { return double(f.a[size_t(lj) * lr + li]); });
  for (int lj = 0; lj < f.local_cols; ++lj)
    for (size_t li = 0; li < lr; ++li)
      if (sums[gi[li]] > 1.0) f.a[size_t(lj) * lr + li] = float(f.a[size_t(lj) * lr + li] / sums[gi[li]]);  // float rounding only
  return out;
}

std::vector<glm::vec3> direct_from_emitters(const Grid& g, const DistFormFactors& ff, const Patches& patches) {
  const DistMatrix& f = ff.f;
  const uint32_t n = f.n;
  const size_t lr = size_t(f.local_rows);
  const std::vector<uint32_t> gi = local_rows(g, f), gj = local_cols(g, f);
  // Each row's parts over blocks of kSumBlock columns, then the parts in order (blocked_totals), as
  // direct_from_emitters (stages/lights.cpp) adds them on one process.
  const uint32_t blocks = (n + kSumBlock - 1) / kSumBlock;
  std::vector<double> parts(size_t(n) * 3 * blocks, 0.0);
  for (int lj = 0; lj < f.local_cols; ++lj) {
    const glm::vec3 e = patches.emission[gj[size_t(lj)]];
    if (!glm::any(glm::greaterThan(e, glm::vec3(0.0f)))) continue;
    const uint32_t block = gj[size_t(lj)] / kSumBlock;
    for (size_t li = 0; li < lr; ++li)
      for (int c = 0; c < 3; ++c)
        parts[(size_t(gi[li]) * 3 + size_t(c)) * blocks + block] += double(f.a[size_t(lj) * lr + li]) * double(e[c]);
  }
  const std::vector<double> sum = blocked_totals(g, parts, blocks);
  std::vector<glm::vec3> h(n);
  for (uint32_t i = 0; i < n; ++i) h[i] = glm::vec3(glm::dvec3(sum[3 * i], sum[3 * i + 1], sum[3 * i + 2]) * M_PI);
  return h;
}

// ---------------------------------------------------------------------------------------------
// Transport on the symmetric form
// ---------------------------------------------------------------------------------------------

namespace {

// linalg::multiply_blocks' storage for distributed c = a b (or c += a b) with a rows x n, b n x n
// and c rows x n, all in the grid's blocks: SUMMA, step k's block column of a broadcast along each
// process row from process column k mod npcol, b's block row k along each process column from
// process row k mod nprow, each into a panel buffer; then every block of c is one sgemm per step.
struct SummaBlocks {
  const Grid& g;
  const DistMatrix &a, &b;
  DistMatrix& c;
  std::vector<float> a_panel, b_panel;  // lr_a x nb (ld lr_a), nb x lc_b (ld nb)
  SummaBlocks(const Grid& grid, const DistMatrix& a_, const DistMatrix& b_, DistMatrix& c_)
      : g(grid), a(a_), b(b_), c(c_), a_panel(size_t(a_.local_rows) * size_t(grid.nb)), b_panel(size_t(grid.nb) * size_t(b_.local_cols)) {}
  uint32_t size(uint32_t k) const { return std::min(uint32_t(g.nb), b.m - k * uint32_t(g.nb)); }
  bool holds(uint32_t bi, uint32_t bj) const {
    return int(bi % uint32_t(g.nprow)) == g.myrow && int(bj % uint32_t(g.npcol)) == g.mycol;
  }
  void share(uint32_t k) {
    const uint32_t nb = uint32_t(g.nb), kb = size(k);
    const int a_root = owner(k * nb, g.nb, g.npcol), b_root = owner(k * nb, g.nb, g.nprow);
    const size_t lra = size_t(a.local_rows), lcb = size_t(b.local_cols), lrb = size_t(b.local_rows);
    if (g.mycol == a_root) std::copy_n(a.a.data() + size_t(to_local(k * nb, g.nb, g.npcol)) * lra, lra * kb, a_panel.data());
    if (g.myrow == b_root) {
      const size_t r0 = to_local(k * nb, g.nb, g.nprow);
      for (size_t lj = 0; lj < lcb; ++lj) std::copy_n(b.a.data() + lj * lrb + r0, kb, b_panel.data() + lj * nb);
    }
    MPI_Bcast(a_panel.data(), int(lra * kb), MPI_FLOAT, a_root, g.context->row);
    MPI_Bcast(b_panel.data(), int(nb * lcb), MPI_FLOAT, b_root, g.context->col);
  }
  const float* a_block(uint32_t bi, uint32_t) const { return a_panel.data() + to_local(bi * uint32_t(g.nb), g.nb, g.nprow); }
  const float* b_block(uint32_t, uint32_t bj) const {
    return b_panel.data() + size_t(to_local(bj * uint32_t(g.nb), g.nb, g.npcol)) * size_t(g.nb);
  }
  float* c_block(uint32_t bi, uint32_t bj) const {
    return c.a.data() + size_t(to_local(bj * uint32_t(g.nb), g.nb, g.npcol)) * size_t(c.local_rows) + to_local(bi * uint32_t(g.nb), g.nb, g.nprow);
  }
  int lda() const { return std::max(1, a.local_rows); }
  int ldb() const { return g.nb; }
  int ldc() const { return std::max(1, c.local_rows); }
};

// c = a b (c += a b when accumulate) in the same bits as linalg::multiply_blocks on one process.
void multiply(const Grid& g, const DistMatrix& a, const DistMatrix& b, DistMatrix& c, bool accumulate = false) {
  SummaBlocks st(g, a, b, c);
  linalg::OneThread one;
  linalg::multiply_blocks(a.m, b.n, uint32_t(g.nb), accumulate, st);
}

void add(DistMatrix& s, const DistMatrix& w) {
  for (size_t k = 0; k < s.a.size(); ++k) s.a[k] += w.a[k];
}

// S = A + A^2 + ... + A^(k-1) for channel c by binary powering, the same steps as transport()
// (stages/transport.cpp): doubling Q_2m = Q_m + A^m Q_m, A^2m = (A^m)^2; increment Q_m+1 = A (I + Q_m),
// A^m+1 = A A^m; every product by multiply (linalg::multiply_blocks). k = 1: S = 0.
void bounce_polynomial(const Grid& g, const DistMatrix& f, const Patches& patches, int c, uint32_t k, DistMatrix& a, DistMatrix& power,
                       DistMatrix& work, DistMatrix& s, double* gflop) {
  const auto multiply = [&](const DistMatrix& x, const DistMatrix& y, DistMatrix& z) { dist::multiply(g, x, y, z); };
  if (k == 1) return;  // s is all zeros
  const size_t lr = size_t(f.local_rows);
  const std::vector<uint32_t> gi = local_rows(g, f), gj = local_cols(g, f);
  for (int lj = 0; lj < f.local_cols; ++lj) {
    const float r = patches.albedo[gj[size_t(lj)]][c];
    for (size_t li = 0; li < lr; ++li) a.a[size_t(lj) * lr + li] = f.a[size_t(lj) * lr + li] * r;
  }
  auto add_identity = [&](DistMatrix& q) {
    for (int lj = 0; lj < f.local_cols; ++lj)
      for (size_t li = 0; li < lr; ++li)
        if (gi[li] == gj[size_t(lj)]) q.a[size_t(lj) * lr + li] += 1.0f;
  };
  const double product = 2.0 * double(f.n) * f.n * f.n * 1e-9;
  const uint32_t m = k - 1;
  int top = 31;
  while (!(m >> top & 1u)) --top;
  s.a = a.a;      // Q_1
  power.a = a.a;  // A^1
  for (int bit = top - 1; bit >= 0; --bit) {
    const bool last = bit == 0;
    multiply(power, s, work);
    add(s, work);
    *gflop += product;
    if (!last) {
      multiply(power, power, work);
      std::swap(power.a, work.a);
      *gflop += product;
    }
    if (m >> bit & 1u) {
      add_identity(s);
      multiply(a, s, work);
      std::swap(s.a, work.a);
      *gflop += product;
      if (bit > 0) {
        multiply(a, power, work);
        std::swap(power.a, work.a);
        *gflop += product;
      }
    }
  }
}


// linalg::sweep_blocks' storage for a distributed n x n matrix whose descriptor's blocks are the
// sweep's (every pivot block on one rank): the pivot block's spotrf / spotri on its holder, L
// broadcast to every rank; the cross's blocks broadcast from their holders (every rank gets the
// whole cross, n x nb floats twice, so that each can update its own blocks with one call each).
struct DistBlocks {
  const Grid& g;
  DistMatrix& m;
  int rank_of(uint32_t bi, uint32_t bj) const {
    return Cblacs_pnum(g.context->blacs, int(bi % uint32_t(g.nprow)), int(bj % uint32_t(g.npcol)));
  }
  bool holds(uint32_t bi, uint32_t bj) const { return rank_of(bi, bj) == g.rank; }
  float* block(uint32_t bi, uint32_t bj) const {
    return m.a.data() + size_t(to_local(bj * uint32_t(g.nb), g.nb, g.npcol)) * size_t(ld()) + to_local(bi * uint32_t(g.nb), g.nb, g.nprow);
  }
  int ld() const { return m.desc[8]; }
  bool factor(uint32_t k, uint32_t kb, float* l) const {
    int ok = 0;
    const int root = rank_of(k, k);
    if (root == g.rank) {
      float* b = block(k, k);
      ok = linalg::factor_block(int(kb), b, ld()) ? 1 : 0;
      for (uint32_t j = 0; j < kb; ++j) std::copy_n(b + size_t(j) * size_t(ld()), kb, l + size_t(j) * kb);
    }
    MPI_Bcast(&ok, 1, MPI_INT, root, g.context->world);
    if (ok) MPI_Bcast(l, int(kb * kb), MPI_FLOAT, root, g.context->world);
    return ok != 0;
  }
  void share_cross(uint32_t k, uint32_t kb, float* row, float* col) const {
    const uint32_t nb = uint32_t(g.nb), n = m.n, blocks = (n + nb - 1) / nb;
    std::vector<MPI_Request> requests;
    for (uint32_t b = 0; b < blocks; ++b) {
      if (b == k) continue;
      const int count = int(kb * std::min(nb, n - b * nb));
      float* at = (b < k ? row : col) + size_t(b) * nb * kb;
      requests.emplace_back();
      MPI_Ibcast(at, count, MPI_FLOAT, b < k ? rank_of(k, b) : rank_of(b, k), g.context->world, &requests.back());
    }
    MPI_Waitall(int(requests.size()), requests.data(), MPI_STATUSES_IGNORE);
  }
  bool invert(uint32_t k, uint32_t kb) const {
    int failed = 0;
    if (holds(k, k)) failed = linalg::invert_negate_block(int(kb), block(k, k), ld()) ? 0 : 1;
    MPI_Allreduce(MPI_IN_PLACE, &failed, 1, MPI_INT, MPI_MAX, g.context->world);
    return failed == 0;
  }
};

}  // namespace

DistTransport transport(const Grid& g, DistFormFactors& ff, const Patches& patches, const TransportOptions& options) {
  const DistMatrix& f = ff.f;
  const uint32_t n = f.n;
  const size_t lr = size_t(f.local_rows), local = f.local_elements();
  const double t0 = MPI_Wtime();
  DistTransport out;
  DistMatrix a, power, work;  // the bounce polynomial: A, A^m, a product
  {
    std::string error;
    const MemoryEstimate est = memory_estimate(g, n, options.bounces, 0);
    const uint64_t avail = memory_per_rank(g) + local * 4;  // F is already held
    if (est.transport > avail)
      error = "the transport needs " + mib(est.transport) + " per rank (" + std::to_string(n) + " patches on " + std::to_string(g.size) +
              " ranks) but only " + mib(avail) + " are available; use fewer --patches or more ranks";
    else
      try {
        for (auto& s : out.s) s = make_matrix(g, n, n);
        if (options.bounces > 1) a = make_matrix(g, n, n), power = make_matrix(g, n, n), work = make_matrix(g, n, n);
      } catch (const std::bad_alloc&) {
        error = "out of memory in the transport allocating " + mib(est.transport - local * 4) + " per rank; use fewer --patches or more ranks";
      }
    checkpoint(g, error);
  }
  const std::vector<uint32_t> gi = local_rows(g, f), gj = local_cols(g, f);
  Progress progress("transport", 3, options.progress && g.rank == 0);
  for (int c = 0; c < 3; ++c) {
    // w_j = sqrt(rho_j / a_j), so that B_ij = w_i w_j a_i F_ij (B = T A T^-1, T = diag(sqrt(a rho))).
    std::vector<double> rho(n), t(n), w(n);
    std::vector<uint32_t> dark;
    for (uint32_t j = 0; j < n; ++j) {
      rho[j] = patches.albedo[j][c];
      t[j] = std::sqrt(double(patches.area[j]) * rho[j]);
      w[j] = std::sqrt(rho[j] / double(patches.area[j]));
      if (!(patches.albedo[j][c] > 0.0f)) dark.push_back(j);
    }
    // Perron root of A = F diag(rho) by power iteration from the all-ones vector (as transport()).
    {
      // Each rank's part of y = A x over its local rows, one contiguous column at a time (an axpy
      // the compiler vectorises), then placed at the global rows and summed over the ranks.
      std::vector<double> x(n, 1.0), y_local(lr);
      double radius = 0.0;
      for (int it = 0; it < 40; ++it) {
        std::fill(y_local.begin(), y_local.end(), 0.0);
        for (int lj = 0; lj < f.local_cols; ++lj) {
          const uint32_t j = gj[size_t(lj)];
          const double coefficient = double(patches.albedo[j][c]) * x[j];
          const float* column = f.a.data() + size_t(lj) * lr;  // data(): a rank may hold no rows (lr = 0)
#pragma omp simd
          for (size_t li = 0; li < lr; ++li) y_local[li] += double(column[li]) * coefficient;
        }
        std::vector<double> y(n, 0.0);
        for (size_t li = 0; li < lr; ++li) y[gi[li]] = y_local[li];
        sum_all(g, y);
        radius = power_step(x, y);
        if (radius == 0.0) break;
      }
      out.spectral_radius[c] = radius;
      if (options.bounces == 0 && radius >= 1.0 - 1e-4)
        throw AgreedError("the transport does not converge: spectral radius of F diag(albedo) is " + std::to_string(radius) + " in channel " +
                          "RGB"[c] + " (albedo 1 in a closed scene); lower the albedo or use --bounces K");
    }
    if (options.bounces != 0) {
      bounce_polynomial(g, f, patches, c, options.bounces, a, power, work, out.s[c], &out.gflop);
      progress.advance();
      continue;
    }
    // M = I - B in S's own storage, M_ij = delta_ij - w_i w_j a_i F_ij, from F's lower triangle (the
    // sweep reads no other). Dark rows and columns: the identity's, so M stays positive definite
    // and its inverse is the identity there.
    DistMatrix& s = out.s[c];
    const auto lower_lit = [&](uint32_t i, uint32_t j) { return i >= j && rho[i] > 0.0 && rho[j] > 0.0; };
    tbb::parallel_for(0, f.local_cols, [&](int lj) {
      const uint32_t j = gj[size_t(lj)];
      for (size_t li = 0; li < lr; ++li) {
        const uint32_t i = gi[li];
        const size_t at = size_t(lj) * lr + li;
        double value = i == j ? 1.0 : 0.0;
        if (lower_lit(i, j)) value -= symmetric_coupling(w[i], w[j], patches.area[i], f.a[at]);
        s.a[at] = float(value);
      }
    });
    // The sweep leaves -M^-1 in the lower triangle (linalg::sweep_blocks), in float as the
    // single-process solve (TransportSolver::kSweep in radiosity.hpp), the same one-block calls.
    {
      DistBlocks blocks{g, s};
      linalg::OneThread one;
      if (!linalg::sweep_blocks(n, uint32_t(g.nb), blocks)) throw AgreedError("the transport matrix I - A is not positive definite");
    }
    // The diagonal S_ii = (M^-1 B)_ii = sum_l M^-1_il B_li (not M^-1_ii - 1, which cancels in
    // float), in the single process's order (diagonal_parts in stages/transport.hpp): each rank the
    // parts of its lower blocks, each part made on one rank alone, so that their sum over the
    // ranks is exact; then each row's parts in block order.
    const uint32_t nb = uint32_t(g.nb), blocks = (n + nb - 1) / nb;
    std::vector<double> parts(size_t(n) * blocks, 0.0), diagonal(n);
    {
      DistBlocks st{g, s};
      std::vector<std::pair<uint32_t, uint32_t>> lower;
      for (uint32_t bj = 0; bj < blocks; ++bj)
        for (uint32_t bi = bj; bi < blocks; ++bi)
          if (st.holds(bi, bj)) lower.push_back({bi, bj});
      tbb::parallel_for(size_t(0), lower.size(), [&](size_t k) {
        const auto [bi, bj] = lower[k];
        const float* sb = st.block(bi, bj);
        const float* fb = f.a.data() + (sb - s.a.data());  // F's block at the same place
        const size_t ld = size_t(st.ld());
        diagonal_parts(n, nb, bi, bj,
                       [&](uint32_t i, uint32_t l) {
                         if (!(rho[i] > 0.0 && rho[l] > 0.0)) return 0.0;
                         const size_t at = size_t(l - bj * nb) * ld + (i - bi * nb);
                         return -double(sb[at]) * symmetric_coupling(w[i], w[l], patches.area[i], fb[at]);
                       },
                       parts.data());
      });
    }
    diagonal = blocked_totals(g, parts, blocks);
    std::vector<double>().swap(parts);
    // S_ij = M^-1_ij t_j / t_i off the diagonal, from the lower triangle: the upper one's entries
    // S_ji = M^-1_ij t_i / t_j first (update_with_mirror, in place), then the lower's.
    update_with_mirror(g, s, true, [&](uint32_t j, uint32_t i, float, float raw) {
      return lower_lit(i, j) ? transport_entry(raw, t[j], t[i]) : 0.0f;
    });
    tbb::parallel_for(0, f.local_cols, [&](int lj) {
      const uint32_t j = gj[size_t(lj)];
      for (size_t li = 0; li < lr; ++li) {
        const uint32_t i = gi[li];
        if (i < j) continue;
        const size_t at = size_t(lj) * lr + li;
        float sv = 0.0f;
        if (lower_lit(i, j)) sv = i == j ? float(diagonal[i]) : transport_entry(s.a[at], t[i], t[j]);
        s.a[at] = sv;
      }
    });
    if (!dark.empty()) {
      // Rows of the dark patches Z: S_ZP = A_ZP (I - A_PP)^-1 = A_ZP (I + S_PP); A's columns of Z
      // are zero and so are S's rows of Z so far, so Y = X + X S over all columns with X = A_Z.
      const uint32_t d = uint32_t(dark.size());
      std::vector<uint32_t> rows(d);
      for (uint32_t r = 0; r < d; ++r) rows[r] = r;
      DistMatrix xz = make_matrix(g, d, n), y = make_matrix(g, d, n);
      copy_rows(g, f, dark, xz, rows);
      for (int lj = 0; lj < xz.local_cols; ++lj) {
        const float r = patches.albedo[gj[size_t(lj)]][c];
        for (int li = 0; li < xz.local_rows; ++li) {
          float& value = xz.a[size_t(lj) * size_t(xz.local_rows) + size_t(li)];
          value = value * r;
        }
      }
      y.a = xz.a;
      multiply(g, xz, s, y, true);
      copy_rows(g, y, rows, s, dark);
    }
    // The sweep of all n x n (dark rows and columns too) and the product of the rows of Z.
    out.gflop += (double(n) * n * n + 2.0 * double(dark.size()) * n * n) * 1e-9;
    progress.advance();
  }
  out.seconds = MPI_Wtime() - t0;
  return out;
}

// ---------------------------------------------------------------------------------------------
// Gather
// ---------------------------------------------------------------------------------------------

Transport gather(const Grid& g, DistTransport& t, uint32_t bounces) {
  const uint32_t n = t.s[0].n;
  Transport out;
  out.n = n;
  out.bounces = bounces;
  out.cholesky = bounces == 0;
  out.seconds = t.seconds, out.gflop = t.gflop;
  for (int c = 0; c < 3; ++c) out.spectral_radius[c] = t.spectral_radius[c];
  {
    std::string error;
    if (g.rank == 0) try {
        for (auto& s : out.s) s.assign(size_t(n) * n, 0.0f);
      } catch (const std::bad_alloc&) {
        error = "out of memory gathering S on rank 0 (" + mib(uint64_t(n) * n * 12) + "); use fewer --patches";
      }
    checkpoint(g, error);
  }
  const MPI_Comm world = g.context->world;
  for (int c = 0; c < 3; ++c) {
    DistMatrix& s = t.s[c];
    // Whole local columns per message, at most 2^22 floats each.
    if (g.rank != 0) {
      const size_t lr = size_t(s.local_rows);
      const size_t cols = lr ? std::max<size_t>(1, (size_t(1) << 22) / lr) : size_t(s.local_cols);
      for (size_t c0 = 0; c0 < size_t(s.local_cols); c0 += cols) {
        const size_t c1 = std::min(size_t(s.local_cols), c0 + cols);
        MPI_Send(s.a.data() + c0 * lr, int((c1 - c0) * lr), MPI_FLOAT, 0, c, world);
      }
    } else {
      std::vector<float> buffer;
      for (int pr = 0; pr < g.nprow; ++pr)
        for (int pc = 0; pc < g.npcol; ++pc) {
          const int source = Cblacs_pnum(g.context->blacs, pr, pc);
          const size_t lr = size_t(local_count(n, g.nb, pr, g.nprow)), lc = size_t(local_count(n, g.nb, pc, g.npcol));
          const size_t cols = lr ? std::max<size_t>(1, (size_t(1) << 22) / lr) : lc;
          for (size_t c0 = 0; c0 < lc; c0 += cols) {
            const size_t c1 = std::min(lc, c0 + cols);
            const float* block;
            if (source == 0) {
              block = s.a.data() + c0 * lr;
            } else {
              buffer.resize((c1 - c0) * lr);
              MPI_Recv(buffer.data(), int(buffer.size()), MPI_FLOAT, source, c, world, MPI_STATUS_IGNORE);
              block = buffer.data();
            }
            // Column-major pieces into row-major S, in 64 x 64 tiles (a column walk of S misses
            // the cache on every element), the tiles' rows in parallel.
            constexpr size_t kTile = 64;
            tbb::parallel_for(size_t(0), (lr + kTile - 1) / kTile, [&](size_t tile) {
              const size_t l0 = tile * kTile, l1 = std::min(lr, l0 + kTile);
              for (size_t j0 = c0; j0 < c1; j0 += kTile)
                for (size_t li = l0; li < l1; ++li) {
                  float* row = &out.s[c][size_t(to_global(uint32_t(li), g.nb, pr, g.nprow)) * n];
                  for (size_t lj = j0; lj < std::min(c1, j0 + kTile); ++lj)
                    row[to_global(uint32_t(lj), g.nb, pc, g.npcol)] = block[(lj - c0) * lr + li];
                }
            });
          }
        }
    }
    free_matrix(s);
  }
  return out;
}

}  // namespace radiosity::dist
