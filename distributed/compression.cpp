// compression.cpp - the compression where S lives (radiosity.hpp's compress, step for step:
// stages/compression.hpp): whole rows within each process row, outliers and row factors per rank,
// maxima and column projections reduced, the order on rank 0, BC1 block rows on their ranks.
// Compiled only with RADIOSITY_MPI (CMakeLists.txt), with distributed.cpp (mpi.hpp: what they share).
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
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <new>
#include <thread>

#include "stages/linalg.hpp"
#include "stages/progress.hpp"
#include "stages/visibility.hpp"
#include "stages/compression.hpp"

namespace radiosity::dist {

// ---------------------------------------------------------------------------------------------
// Compression
// ---------------------------------------------------------------------------------------------

namespace {

// A byte stream of plain values (the rows and blocks the ranks send each other).
struct Writer {
  std::vector<uint8_t> b;
  void bytes(const void* p, size_t count) {
    if (count) b.insert(b.end(), static_cast<const uint8_t*>(p), static_cast<const uint8_t*>(p) + count);
  }
  template <class T>
  void put(const T& v) { bytes(&v, sizeof v); }
};
struct Reader {
  const uint8_t* p;
  const uint8_t* end;
  void bytes(void* out, size_t count) {
    assert(size_t(end - p) >= count);
    if (count) std::memcpy(out, p, count);
    p += count;
  }
  template <class T>
  T get() {
    T v;
    bytes(&v, sizeof v);
    return v;
  }
};

// A row's outliers in a stream: their count, columns and values.
void put_outliers(Writer& w, const compression::RowPart& p) {
  w.put(uint32_t(p.outlier_col.size()));
  w.bytes(p.outlier_col.data(), p.outlier_col.size() * 4);
  w.bytes(p.outlier_value.data(), p.outlier_value.size() * sizeof(glm::vec3));
}
void get_outliers(Reader& r, compression::RowPart& p) {
  p.outlier_col.resize(r.get<uint32_t>());
  p.outlier_value.resize(p.outlier_col.size());
  r.bytes(p.outlier_col.data(), p.outlier_col.size() * 4);
  r.bytes(p.outlier_value.data(), p.outlier_value.size() * sizeof(glm::vec3));
}

// out[r] to rank r of comm, for every r; returns what the ranks sent this one, concatenated in rank
// order. The caller keeps every piece below 2^31 bytes (rounds).
std::vector<uint8_t> all_to_all(MPI_Comm comm, const std::vector<Writer>& out) {
  int size = 0;
  MPI_Comm_size(comm, &size);
  const size_t procs = size_t(size);
  std::vector<int> send_counts(procs), send_offsets(procs), recv_counts(procs), recv_offsets(procs);
  std::vector<uint8_t> send;
  for (int r = 0; r < size; ++r) {
    send_offsets[size_t(r)] = int(send.size());
    send_counts[size_t(r)] = int(out[size_t(r)].b.size());
    send.insert(send.end(), out[size_t(r)].b.begin(), out[size_t(r)].b.end());
  }
  MPI_Alltoall(send_counts.data(), 1, MPI_INT, recv_counts.data(), 1, MPI_INT, comm);
  size_t total = 0;
  for (int r = 0; r < size; ++r) recv_offsets[size_t(r)] = int(total), total += size_t(recv_counts[size_t(r)]);
  assert(total < (size_t(1) << 31));
  std::vector<uint8_t> recv(total);
  MPI_Alltoallv(send.data(), send_counts.data(), send_offsets.data(), MPI_BYTE, recv.data(), recv_counts.data(), recv_offsets.data(), MPI_BYTE,
                comm);
  return recv;
}

// A byte vector of any size from `source` to rank 0 (world), in pieces of at most 2^30 bytes; tags
// of their own (gather's are the channels, 0-2).
constexpr int kTagSize = 101, kTagBytes = 102;
void send_to_root(const Grid& g, const std::vector<uint8_t>& v) {
  const uint64_t size = v.size();
  MPI_Send(&size, 1, MPI_UINT64_T, 0, kTagSize, g.context->world);
  for (size_t at = 0; at < v.size(); at += size_t(1) << 30)
    MPI_Send(v.data() + at, int(std::min(v.size() - at, size_t(1) << 30)), MPI_BYTE, 0, kTagBytes, g.context->world);
}
std::vector<uint8_t> receive_at_root(const Grid& g, int source) {
  uint64_t size = 0;
  MPI_Recv(&size, 1, MPI_UINT64_T, source, kTagSize, g.context->world, MPI_STATUS_IGNORE);
  std::vector<uint8_t> v(size);
  for (size_t at = 0; at < v.size(); at += size_t(1) << 30)
    MPI_Recv(v.data() + at, int(std::min(v.size() - at, size_t(1) << 30)), MPI_BYTE, source, kTagBytes, g.context->world, MPI_STATUS_IGNORE);
  return v;
}

// Whole rows of S: this rank's share of its process row's rows (local row l of the process row
// goes to process column l mod npcol), all n columns, row-major per channel. Gathered from the
// process row's ranks one channel at a time, in rounds of a few MiB, each channel of the
// block-cyclic S freed as soon as it is copied: at most one channel of both layouts at once.
struct RowSlab {
  std::vector<uint32_t> rows;  // patch rows, ascending
  std::vector<float> s[3];     // rows.size() x n each
};

RowSlab to_rows(const Grid& g, DistTransport& t, size_t round_bytes) {
  const uint32_t n = t.s[0].n;
  const int lr = t.s[0].local_rows, lc = t.s[0].local_cols;
  RowSlab slab;
  for (int l = g.mycol; l < lr; l += g.npcol) slab.rows.push_back(to_global(uint32_t(l), g.nb, g.myrow, g.nprow));
  // The global columns of each process column's local ones.
  std::vector<std::vector<uint32_t>> cols(size_t(g.npcol));
  for (int pc = 0; pc < g.npcol; ++pc)
    for (int l = 0; l < local_count(n, g.nb, pc, g.npcol); ++l) cols[size_t(pc)].push_back(to_global(uint32_t(l), g.nb, pc, g.npcol));
  // Rounds of local rows [l0, l1), the same on every rank of the process row (the first process
  // column holds the most columns): at most round_bytes sent by a rank per round.
  const int round = std::max(1, int(round_bytes / 4 / size_t(std::max(local_count(n, g.nb, 0, g.npcol), 1))));
  for (int c = 0; c < 3; ++c) {
    {
      std::string error;
      try {
        slab.s[c].assign(slab.rows.size() * size_t(n), 0.0f);
      } catch (const std::bad_alloc&) {
        error = "out of memory in the compression gathering rows of S (" + mib(slab.rows.size() * size_t(n) * 4) + "); use more ranks";
      }
      checkpoint(g, error);
    }
    const DistMatrix& s = t.s[c];
    for (int l0 = 0; l0 < lr; l0 += round) {
      const int l1 = std::min(lr, l0 + round);
      // Row l's local columns to process column l mod npcol, as the (l - l0) / npcol-th row of
      // its message; read down the local columns in tiles of 64 rows (S is column-major: a row
      // walk would miss the cache on every element), the tiles in parallel.
      std::vector<Writer> out(size_t(g.npcol));
      for (int pc = 0; pc < g.npcol; ++pc) {
        int count = 0;
        for (int l = l0; l < l1; ++l) count += l % g.npcol == pc;
        out[size_t(pc)].b.resize(size_t(count) * size_t(lc) * 4);
      }
      auto row_of = [&](int l) {
        const int first = l0 + ((l % g.npcol - l0 % g.npcol) + g.npcol) % g.npcol;  // the first row of l's destination in the round
        return reinterpret_cast<float*>(out[size_t(l % g.npcol)].b.data()) + size_t((l - first) / g.npcol) * size_t(lc);
      };
      constexpr int kTile = 64;
      tbb::parallel_for(0, (l1 - l0 + kTile - 1) / kTile, [&](int tile) {
        const int t0 = l0 + tile * kTile, t1 = std::min(l1, t0 + kTile);
        float* rows_out[kTile];
        for (int l = t0; l < t1; ++l) rows_out[l - t0] = row_of(l);
        for (int j = 0; j < lc; ++j) {
          const float* column = s.a.data() + size_t(j) * size_t(lr);
          for (int l = t0; l < t1; ++l) rows_out[l - t0][j] = column[l];
        }
      });
      const std::vector<uint8_t> in = all_to_all(g.context->row, out);
      // From process column pc: my rows of this round, each with pc's local columns.
      size_t at = 0;
      for (int pc = 0; pc < g.npcol; ++pc)
        for (int l = l0 + ((g.mycol - l0 % g.npcol) + g.npcol) % g.npcol; l < l1; l += g.npcol) {
          float* row = &slab.s[c][size_t(l / g.npcol) * n];
          const std::vector<uint32_t>& gc = cols[size_t(pc)];
          const float* from = reinterpret_cast<const float*>(in.data() + at);
          for (size_t j = 0; j < gc.size(); ++j) row[gc[j]] = from[j];
          at += gc.size() * 4;
        }
      assert(at == in.size());
    }
    free_matrix(t.s[c]);
  }
  return slab;
}

}  // namespace

CompressedTransport compress(const Grid& g, DistTransport& t, const Patches& patches, uint32_t bounces, const CompressOptions& options,
                             const std::function<void(const std::function<void()>&)>& on_root, size_t round_bytes) {
  const uint32_t n = t.s[0].n;
  assert(n == patches.size() && n > 0);
  const double t0 = MPI_Wtime();
  CompressedTransport out = compression::begin(n, bounces, patches, options);
  const uint32_t k = out.outliers_per_row;
  const uint32_t nb = out.padded / 4;
  Progress progress("compress", uint64_t((nb + uint32_t(g.size) - 1) / uint32_t(g.size)) + 2, options.progress && g.rank == 0);

  // 1.-3. On whole rows: outliers and row factors, the channel maxima reduced over the ranks, the log codes.
  RowSlab slab = to_rows(g, t, round_bytes);
  const size_t rows = slab.rows.size();
  std::vector<compression::RowPart> parts(rows);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, rows, 8), [&](const tbb::blocked_range<size_t>& r) {
    std::vector<std::pair<float, uint32_t>> scratch;
    for (size_t q = r.begin(); q != r.end(); ++q) {
      const float* row[3] = {&slab.s[0][q * n], &slab.s[1][q * n], &slab.s[2][q * n]};
      parts[q] = compression::split_row(row, n, k, out.column_scale, options, scratch);
    }
  });
  float local_max[3] = {0, 0, 0};
  for (const auto& p : parts)
    for (int c = 0; c < 3; ++c) local_max[c] = std::max(local_max[c], p.channel_max[c]);
  float channel_max[3];
  MPI_Allreduce(local_max, channel_max, 3, MPI_FLOAT, MPI_MAX, g.context->world);  // a maximum: exact in any order
  compression::set_log_scale(out, channel_max, options);
  std::vector<uint8_t> codes[3];
  {
    std::string error;
    try {
      for (auto& c : codes) c.resize(rows * n);
    } catch (const std::bad_alloc&) {
      error = "out of memory in the compression allocating the log codes (" + mib(rows * n * 3) + "); use more ranks";
    }
    checkpoint(g, error);
  }
  tbb::parallel_for(size_t(0), rows, [&](size_t q) {
    const float* row[3] = {&slab.s[0][q * n], &slab.s[1][q * n], &slab.s[2][q * n]};
    uint8_t* code[3] = {&codes[0][q * n], &codes[1][q * n], &codes[2][q * n]};
    compression::log_codes(row, n, parts[q], out.column_scale, out.max, out.shift, code);
  });
  for (auto& s : slab.s) std::vector<float>().swap(s);
  out.seconds_log = MPI_Wtime() - t0;
  progress.advance();

  // 4. The permutation: the similarity order's projections, rows on their ranks and columns summed
  // over the ranks (integers: the same bits as one process, compression.hpp), ordered on rank 0.
  const double t1 = MPI_Wtime();
  const bool similar = options.order == Order::kSimilarity && n > 2;
  std::vector<float> features;
  if (similar) {
    constexpr int half = compression::kFeatures / 2;
    const std::vector<int32_t> signs = compression::projection_signs(n, options.seed);
    std::vector<float> mine(rows * half);
    std::vector<int32_t> cols(size_t(n) * half, 0);
    tbb::parallel_for(size_t(0), rows, [&](size_t q) {
      const uint8_t* row[3] = {&codes[0][q * n], &codes[1][q * n], &codes[2][q * n]};
      compression::project_row(row, n, signs, &mine[q * half]);
    });
    const uint8_t* planes[3] = {codes[0].data(), codes[1].data(), codes[2].data()};
    compression::project_columns(planes, slab.rows, n, signs, cols.data());
    const MPI_Comm world = g.context->world;
    if (g.rank == 0) MPI_Reduce(MPI_IN_PLACE, cols.data(), int(cols.size()), MPI_INT32_T, MPI_SUM, 0, world);
    else MPI_Reduce(cols.data(), nullptr, int(cols.size()), MPI_INT32_T, MPI_SUM, 0, world);
    // The rows' halves with their patch indices.
    const int count = int(rows);
    std::vector<int> counts(size_t(g.size)), offsets(size_t(g.size));
    MPI_Gather(&count, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, world);
    int total = 0;
    for (int r = 0; r < g.size; ++r) offsets[size_t(r)] = total, total += counts[size_t(r)];
    std::vector<uint32_t> all_rows(g.rank == 0 ? size_t(total) : 0);
    MPI_Gatherv(slab.rows.data(), count, MPI_UINT32_T, all_rows.data(), counts.data(), offsets.data(), MPI_UINT32_T, 0, world);
    for (int r = 0; r < g.size; ++r) counts[size_t(r)] *= half, offsets[size_t(r)] *= half;
    std::vector<float> all(g.rank == 0 ? size_t(total) * half : 0);
    MPI_Gatherv(mine.data(), count * half, MPI_FLOAT, all.data(), counts.data(), offsets.data(), MPI_FLOAT, 0, world);
    if (g.rank == 0) {
      features.assign(size_t(n) * compression::kFeatures, 0.0f);
      for (size_t q = 0; q < all_rows.size(); ++q) {
        float* f = &features[size_t(all_rows[q]) * compression::kFeatures];
        std::copy_n(&all[q * half], half, f);
        for (int k = 0; k < half; ++k) f[half + k] = float(cols[size_t(all_rows[q]) * half + k]);
      }
    }
  }
  out.perm.assign(n, 0);
  on_root([&] {
    if (similar) out.perm = compression::similarity_order(std::move(features), n);
    else out.perm = reorder({}, n, patches, options.order, options.seed);  // Morton or none (or n <= 2): no codes read
  });
  MPI_Bcast(out.perm.data(), int(n), MPI_UINT32_T, 0, g.context->world);
  std::vector<uint32_t> texture_index(n);
  for (uint32_t a = 0; a < n; ++a) texture_index[out.perm[a]] = a;
  out.seconds_order = MPI_Wtime() - t1;
  progress.advance();

  // 5.-7. Texture block row `by` on rank by mod size: its four rows of codes (columns permuted) and
  // their RowParts sent there in rounds of about round_bytes (all ranks together), encoded on
  // arrival (finish_block_row).
  const double t2 = MPI_Wtime();
  auto owner_of = [&](uint32_t by) { return int(by % uint32_t(g.size)); };
  std::vector<uint32_t> my_blocks_rows;  // the block rows this rank encodes, ascending
  for (uint32_t by = uint32_t(g.rank); by < nb; by += uint32_t(g.size)) my_blocks_rows.push_back(by);
  std::vector<uint64_t> blocks;
  std::vector<glm::vec3> scale(my_blocks_rows.size() * 4, glm::vec3(1.0f));
  std::vector<compression::RowPart> done(my_blocks_rows.size() * 4);  // texture row 4 q + r's outliers, residuals
  {
    std::string error;
    try {
      blocks.assign(my_blocks_rows.size() * nb, 0);
    } catch (const std::bad_alloc&) {
      error = "out of memory in the compression allocating its BC1 blocks; use more ranks";
    }
    checkpoint(g, error);
  }
  std::vector<uint32_t> local_of(n, UINT32_MAX);  // patch -> index in this rank's rows
  for (size_t q = 0; q < rows; ++q) local_of[slab.rows[q]] = uint32_t(q);
  double sq = 0.0;
  const uint32_t round = std::max<uint32_t>(uint32_t(g.size), uint32_t(round_bytes / (size_t(12) * n)));
  for (uint32_t by0 = 0; by0 < nb; by0 += round) {
    const uint32_t by1 = std::min(nb, by0 + round);
    std::vector<Writer> send(size_t(g.size));
    std::vector<uint8_t> permuted(n);
    for (uint32_t a = 4 * by0; a < std::min(n, 4 * by1); ++a) {
      const uint32_t q = local_of[out.perm[a]];
      if (q == UINT32_MAX) continue;
      Writer& w = send[size_t(owner_of(a / 4))];
      const compression::RowPart& p = parts[q];
      w.put(a), w.put(p.row_max), w.put(p.exact);
      put_outliers(w, p);
      for (int c = 0; c < 3; ++c) {
        const uint8_t* src = &codes[c][size_t(q) * n];
        for (uint32_t b = 0; b < n; ++b) permuted[b] = src[out.perm[b]];
        w.bytes(permuted.data(), n);
      }
    }
    const std::vector<uint8_t> in = all_to_all(g.context->world, send);
    send.clear();
    // The rows that came, by texture row, pointing into `in`.
    std::vector<compression::TextureRow> texture(size_t(4) * (by1 - by0));
    Reader rd{in.data(), in.data() + in.size()};
    while (rd.p < rd.end) {
      const uint32_t a = rd.get<uint32_t>();
      assert(owner_of(a / 4) == g.rank && a / 4 >= by0 && a / 4 < by1);
      compression::RowPart& p = done[size_t(a / 4 / uint32_t(g.size)) * 4 + a % 4];
      p.row_max = rd.get<float>();
      p.exact = rd.get<glm::dvec3>();
      get_outliers(rd, p);
      compression::TextureRow& tr = texture[a - 4 * by0];
      tr.part = &p;
      for (int c = 0; c < 3; ++c) tr.codes[c] = rd.p, rd.p += n;
    }
    std::vector<uint32_t> mine;
    for (uint32_t by = by0; by < by1; ++by)
      if (owner_of(by) == g.rank) mine.push_back(by);
    sq += tbb::parallel_reduce(
        tbb::blocked_range<size_t>(0, mine.size()), 0.0,
        [&](const tbb::blocked_range<size_t>& r, double acc) {
          for (size_t m = r.begin(); m != r.end(); ++m) {
            const uint32_t by = mine[m], q = by / uint32_t(g.size);
            acc += compression::finish_block_row(out, texture_index, by, &texture[size_t(by - by0) * 4], options, &blocks[size_t(q) * nb],
                                                 &scale[size_t(q) * 4]);
          }
          return acc;
        },
        std::plus<double>());
    progress.advance(mine.size());
  }
  for (auto& c : codes) std::vector<uint8_t>().swap(c);
  parts.clear();

  // To rank 0: every block row's blocks, row factors and outliers (residuals now). Rank 0's
  // blocks are allocated first, so that running out of memory there ends at a checkpoint.
  {
    std::string error;
    if (g.rank == 0) try {
        out.blocks.assign(size_t(nb) * nb, 0);
      } catch (const std::bad_alloc&) {
        error = "out of memory on rank 0 allocating the BC1 blocks (" + mib(uint64_t(nb) * nb * 8) + "); use fewer --patches";
      }
    checkpoint(g, error);
  }
  double sq_all = 0.0;
  MPI_Reduce(&sq, &sq_all, 1, MPI_DOUBLE, MPI_SUM, 0, g.context->world);  // integers: exact in any order
  Writer mine;
  {
    size_t bytes = my_blocks_rows.size() * (4 + size_t(nb) * 8);
    for (const auto& p : done) bytes += 16 + p.outlier_col.size() * 16;
    mine.b.reserve(bytes);
  }
  for (size_t q = 0; q < my_blocks_rows.size(); ++q) {
    const uint32_t by = my_blocks_rows[q];
    mine.put(by);
    mine.bytes(&blocks[q * nb], size_t(nb) * 8);
    for (uint32_t r = 0; r < 4 && 4 * by + r < n; ++r) {
      const compression::RowPart& p = done[q * 4 + r];
      mine.put(scale[q * 4 + r]);
      put_outliers(mine, p);
    }
  }
  std::vector<uint64_t>().swap(blocks);
  done.clear();
  if (g.rank != 0) {
    send_to_root(g, mine.b);
    return out;
  }
  out.row_scale.assign(n, glm::vec3(1.0f));
  std::vector<compression::RowPart> by_patch(n);  // the outliers, by patch row
  for (int r = 0; r < g.size; ++r) {
    const std::vector<uint8_t> in = r == 0 ? std::move(mine.b) : receive_at_root(g, r);
    Reader rd{in.data(), in.data() + in.size()};
    while (rd.p < rd.end) {
      const uint32_t by = rd.get<uint32_t>();
      rd.bytes(&out.blocks[size_t(by) * nb], size_t(nb) * 8);
      for (uint32_t y = 0; y < 4 && 4 * by + y < n; ++y) {
        const uint32_t a = 4 * by + y;
        out.row_scale[a] = rd.get<glm::vec3>();
        get_outliers(rd, by_patch[out.perm[a]]);
      }
    }
  }
  compression::finish(out, by_patch, sq_all);
  out.seconds_encode = MPI_Wtime() - t2;
  return out;
}

}  // namespace radiosity::dist
