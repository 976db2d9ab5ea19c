// distributed.hpp - the precompute's dense stages over MPI ranks: form factors written
// into a ScaLAPACK block-cyclic matrix, the exact transport on its symmetric form (the block
// Gauss-Jordan sweep in float, one-block BLAS calls) and the compression where S lives, its result on rank 0.
// distributed.cpp and compression.cpp are the only translation units that use MPI, BLACS and
// ScaLAPACK (mpi.hpp holds what they share); they are compiled only when CMake's RADIOSITY_MPI is
// on. Nothing here names an MPI type: the communicators and the BLACS context live behind Grid.
//
// Every stage is collective: all ranks of the grid call it with the same arguments (the same
// patches: check_same on patch_hash first). Errors: a stage that fails on some ranks (a file, the
// memory) ends on every rank at the next checkpoint with one message, that of the lowest failing
// rank (AgreedError); anything that cannot wait for a checkpoint ends the job with MPI_Abort after
// printing (abort_job).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "radiosity.hpp"
#include "stages/simplify.hpp"
#include "stages/form_factors.hpp"
#include "stages/lights.hpp"

namespace radiosity::dist {

// True when this process was started by mpirun (OpenMPI's OMPI_COMM_WORLD_SIZE, or PMI_SIZE /
// PMIX_RANK of other launchers); the CLI then takes the distributed path, at np = 1 too.
bool under_mpirun();

// MPI_Init on construction, MPI_Finalize on destruction (one per process, main's scope).
class Session {
 public:
  Session(int* argc, char*** argv);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;
};

struct Context;  // MPI communicators (world, process row, process column) and the BLACS context

// The ranks as a BLACS process grid nprow x npcol (as square as the rank count allows, nprow <=
// npcol; row-major rank order), and the block size nb of every distributed matrix: the sweep's
// pivot block too (transport below), so that each pivot block lives on one rank. 256 as the
// single-process sweep (linalg::kBlock), whose blocks it must be for the same bits: each update is
// then one rank-256 sgemm per block, and the serial pivot steps and cross broadcasts (n / nb of each) stay few;
// a smaller nb balances the last blocks better but halves each update's rank (measured against 128
// and 64 in results/mpi-blocksize-cornell-4k.txt: 256 the fastest, by a few percent).
// A failure made on purpose, for the tests (tests/mpi_precompute.sh): the environment variable
// RADIOSITY_TEST_FAIL=R:STAGE:KIND makes rank R fail as it enters the stage named STAGE (a name as
// run_stage, run_on_root and collective_stage take it, "the transport"). KIND: oom throws
// std::bad_alloc (what a failed allocation does), crash raises SIGSEGV (a fault), kill raises
// SIGKILL (the kernel's out-of-memory killer). Unset: nothing. A value of another form is refused.
struct FailureInjection {
  int rank = -1;
  std::string stage, kind;
};
FailureInjection failure_injection(const char* value);  // value may be null; throws Error when malformed

struct Grid {
  std::shared_ptr<Context> context;
  FailureInjection inject;  // none unless RADIOSITY_TEST_FAIL set it (run_mpi)
  int rank = 0, size = 1;
  int nprow = 1, npcol = 1, myrow = 0, mycol = 0;
  int nb = 256;
  int local_size = 1;  // ranks on this node (OMPI_COMM_WORLD_LOCAL_SIZE), for memory and threads
};
// Collective over MPI_COMM_WORLD. Pre: a Session is alive.
Grid make_grid(int nb = 256);

// A failure every rank knows of: thrown on all ranks by checkpoint; the CLI prints it on rank 0 only.
struct AgreedError : Error {
  using Error::Error;
};
// Collective: `error` is this rank's failure in the stage just run ("" = none). When any rank
// failed, throws AgreedError on every rank with the lowest failing rank's message, prefixed by the
// rank ("rank 1: ...") when only some of the ranks failed.
void checkpoint(const Grid& g, const std::string& error);
// Runs fn on every rank, turns its exception (bad_alloc: "out of memory in STAGE") into this rank's
// error, then checkpoint. fn must not call collectives itself after its first throw point.
void run_stage(const Grid& g, const std::string& stage, const std::function<void()>& fn);
// Runs fn on rank 0 alone (the stages not distributed yet: the compression, the receivers, the
// file) while the other ranks wait asleep, not polling a core, so that rank 0 may use its node's
// cores; then checkpoint, with rank 0's error as run_stage has it.
void run_on_root(const Grid& g, const std::string& stage, const std::function<void()>& fn);
// Marks this rank as entering `stage`: the line a fatal signal prints names it (handle_fatal_signals),
// and the injected failure (Grid::inject) happens here when it names this rank and stage.
void enter_stage(const Grid& g, const std::string& stage);
// Installs handlers for SIGSEGV, SIGBUS, SIGFPE, SIGILL and SIGABRT that print one line,
// "radiosity: error: rank R: SIGSEGV (a fault) in STAGE", and end the process by the same signal
// (mpirun then ends the job). SIGKILL cannot be caught: mpirun's own report names the rank.
void handle_fatal_signals(const Grid& g);
// Runs one collective stage (the form factors, the transport, the compression) on every rank:
// enter_stage, then fn; an exception on this rank that is not agreed by all (a failed allocation
// deep in a stage, where the other ranks wait in a collective and cannot reach a checkpoint) ends
// the job with abort_job's one line naming the rank and the stage ("out of memory in the
// transport"). AgreedError passes through.
void collective_stage(const Grid& g, const std::string& stage, const std::function<void()>& fn);
// Prints "radiosity: error: rank R: message" and ends every rank (MPI_Abort, exit status 1): for a
// failure inside a collective stage, where the other ranks cannot reach a checkpoint.
[[noreturn]] void abort_job(const Grid& g, const std::string& message);

// Collective: throws AgreedError, naming the ranks that disagree with rank 0, unless `value` is the
// same on every rank ("the patch sets differ between ranks: rank 0 has ..., rank 2 ...").
void check_same(const Grid& g, uint64_t value, const std::string& what);
// FNV-1a 64 of what every later stage reads of the patches: grid, centres, normals, areas, albedos,
// emission, voxels, fans, samples and the piece table.
uint64_t patch_hash(const Patches& patches);

// Every rank's value at rank 0 (other ranks get an empty vector); collective.
std::vector<double> gather_to_root(const Grid& g, double value);

// An m x n float matrix distributed block-cyclically (nb x nb blocks, first block at process
// (0, 0)): this rank holds local_rows x local_cols of it, column-major as ScaLAPACK stores it.
// desc is its ScaLAPACK array descriptor.
struct DistMatrix {
  uint32_t m = 0, n = 0;
  int desc[9] = {};
  int local_rows = 0, local_cols = 0;
  std::vector<float> a;
  size_t local_elements() const { return size_t(local_rows) * size_t(local_cols); }
};

// Bytes this rank holds at the peak of each distributed stage for n patches, `bounces` (as
// TransportOptions) and k outliers per row (CompressOptions::outliers_for): local elements x bytes
// per element, the biggest local block of any rank; and rank 0's at the compression's end.
struct MemoryEstimate {
  uint64_t form_factors = 0;  // F, and the shot rows' or the symmetrisation's buffers
  uint64_t transport = 0;     // F and three S (the sweep works in S's storage; or A, A^m and a product besides)
  uint64_t compression = 0;   // S's last channels beside its rows (one channel both ways at once), or the rows beside their codes
  uint64_t root = 0;          // rank 0 after the compression: the BC1 blocks (n^2 / 2 bytes), one rank's share of them, the outliers
  uint64_t local_elements = 0;
};
MemoryEstimate memory_estimate(const Grid& g, uint32_t n, uint32_t bounces, uint32_t outliers_per_row);
// The memory this rank may use now: MemAvailable shared among the node's ranks, and the
// address-space limit (ulimit -v) less what the process already maps.
uint64_t memory_per_rank(const Grid& g);

// Throws Error when this rank's peak (memory_estimate: the largest of its stages) exceeds
// memory_per_rank, naming the stage, the bytes and what to do.
void check_memory(const Grid& g, uint32_t n, uint32_t bounces, uint32_t outliers_per_row);

// Form factors over the ranks: row i is shot (form_factor_row) by one rank of the process row that
// holds row i, and its pieces go to the ranks of that process row that hold its columns; then
// reciprocity and the symmetric Sinkhorn scaling as form_factors does (radiosity.hpp), F_ji from
// the rank of the mirror block (in place, a block column at a time) and the row sums reduced over
// the ranks. Equal to form_factors' F up
// to the order of double sums. sky: every rank's copy. Collective; throws Error when the local
// blocks do not fit (memory_per_rank).
struct DistFormFactors {
  DistMatrix f;
  std::vector<float> sky;
  uint64_t rays = 0, rays_back = 0;
};
DistFormFactors form_factors(const Grid& g, const Patches& patches, const RayScene& rays, const FormFactorOptions& options);

// direct_from_emitters on the distributed F: every rank gets H1.
std::vector<glm::vec3> direct_from_emitters(const Grid& g, const DistFormFactors& f, const Patches& patches);

// The exact transport (bounces = inf) on the symmetric form, distributed: per channel M = I - B
// with B = T A T^-1, T = diag(sqrt(a rho)), from F's lower triangle (a_i F_ij, equal to the upper's
// a_j F_ji to float rounding after symmetrisation); patches of zero albedo get M's identity rows and
// columns, so M stays positive definite, and their rows of S come after, S_ZP = A_ZP (I + S_PP), by
// one SUMMA product of |Z| rows (linalg::multiply_blocks). M is inverted in float, in S's own
// storage, by the block Gauss-Jordan sweep of the single-process solve (linalg::sweep_blocks;
// TransportSolver::kSweep in radiosity.hpp) with nb-row pivot blocks: each block's spotrf / spotri
// on its holder, L and the cross (the pivot's block row and column, n x nb twice) broadcast to
// every rank, each rank's blocks solved and updated by one strsm / sgemm each, n^3 flops in all.
// S_ij = Minv_ij t_j / t_i off the diagonal, the upper triangle from the lower in place (block by
// block to the mirror block's rank, no second matrix); the diagonal from (M^-1 B)_ii, a sum of
// non-negative terms (M^-1_ii - 1 cancels in float), each row's part over each block made on the
// rank that holds it, the parts added in block order on rank 0. So S equals the single-process S
// bit for bit at every rank count: the same one-block calls on the same values in the same order,
// and every sum in the same order (diagonal_parts and the rest in stages/transport.hpp).
// Throws AgreedError when some channel's spectral radius is >= 1 or M is not positive definite.
// Finite bounces (options.bounces = K > 0): S = A + ... + A^(K-1) by the binary powering of
// transport() (radiosity.hpp), every product by linalg::multiply_blocks (SUMMA broadcasts, one sgemm
// per block and step) on the distributed A, in float: the single process's bits.
struct DistTransport {
  DistMatrix s[3];
  double spectral_radius[3] = {0, 0, 0};
  double seconds = 0.0, gflop = 0.0;
};
DistTransport transport(const Grid& g, DistFormFactors& f, const Patches& patches, const TransportOptions& options);

// The compression (radiosity.hpp's compress, step for step: stages/compression.hpp) where S lives. S's
// rows are gathered whole from their process row into a slab per rank (one channel at a time, each
// channel of t freed once copied: t is empty afterwards); each rank splits its rows (outliers, row
// factors), the channel maxima are reduced over the ranks, the log codes made; the similarity
// order's column projections are summed over the ranks and the order is found on rank 0 (on_root
// runs it there: dist::run_on_root with the node's cores) and broadcast; texture block row by goes
// to rank by mod size with its four rows of codes, and is encoded there; rank 0 gathers the blocks,
// the row factors and the outliers. Rank 0's result equals compress() of the gathered S bit for bit
// (the projections and the error sums are sums of integers, exact in any order; bench precompute
// --check tests it); no rank holds more than its share of S and its codes, rank 0 the blocks
// (n^2 / 2 bytes) at the end. Other ranks get n, perm, column_scale, max and shift only. Collective.
// round_bytes: what a rank sends at most in one round of the row exchange (the block rows' rounds
// move about that over all ranks); the default keeps the buffers small beside S, and a test
// passes a few KiB to cross many round boundaries at a small n.
CompressedTransport compress(const Grid& g, DistTransport& t, const Patches& patches, uint32_t bounces, const CompressOptions& options,
                             const std::function<void(const std::function<void()>&)>& on_root, size_t round_bytes = size_t(16) << 20);

// S to rank 0 (bench precompute --check, to compare the distributed compression with compress()
// of the same S), one channel at a time, each freed on the other ranks as it goes: rank 0 gets a
// Transport equal in layout to transport()'s (row-major n x n per channel); the other ranks get
// n, bounces and the statistics only.
Transport gather(const Grid& g, DistTransport& t, uint32_t bounces);

// Seconds since an arbitrary origin, the same clock as MPI_Wtime (for the bench's stage times).
double wall_time();
// The slowest rank's value (collective): a distributed stage takes as long as its last rank.
double max_over_ranks(const Grid& g, double value);

}  // namespace radiosity::dist
