// mpi.hpp - what the distributed precompute's two MPI translation units share (distributed.cpp:
// grid, failures, form factors, transport, gather; compression.cpp: the compression where S lives):
// the BLACS / ScaLAPACK entry points, the communicators, the block-cyclic index maps. Internal to
// distributed/; nothing outside it includes MPI.
#pragma once

#define OMPI_SKIP_MPICXX 1
#include <mpi.h>

#include <cstdint>
#include <string>
#include <vector>

#include "distributed/distributed.hpp"

// BLACS (C interface) and ScaLAPACK's descriptor tools (Fortran interface), as libscalapack-openmpi exports them.
extern "C" {
int Csys2blacs_handle(MPI_Comm comm);
void Cblacs_gridinit(int* context, const char* order, int nprow, int npcol);
void Cblacs_gridinfo(int context, int* nprow, int* npcol, int* myrow, int* mycol);
void Cblacs_gridexit(int context);
int Cblacs_pnum(int context, int prow, int pcol);
int numroc_(const int* n, const int* nb, const int* iproc, const int* isrcproc, const int* nprocs);
void descinit_(int* desc, const int* m, const int* n, const int* mb, const int* nb, const int* irsrc, const int* icsrc,
               const int* context, const int* lld, int* info);
}

namespace radiosity::dist {

struct Context {
  MPI_Comm world = MPI_COMM_NULL, row = MPI_COMM_NULL, col = MPI_COMM_NULL;
  int blacs = -1;
  ~Context() {
    if (blacs >= 0) Cblacs_gridexit(blacs);
    if (row != MPI_COMM_NULL) MPI_Comm_free(&row);
    if (col != MPI_COMM_NULL) MPI_Comm_free(&col);
    if (world != MPI_COMM_NULL) MPI_Comm_free(&world);
  }
};

// A matrix's memory given back (the vector swapped out, not just cleared).
inline void free_matrix(DistMatrix& d) { std::vector<float>().swap(d.a); }
// Bytes as the error messages write them: whole MiB, rounded up.
inline std::string mib(uint64_t bytes) { return std::to_string((bytes + (1u << 20) - 1) >> 20) + " MiB"; }

// Local rows (or columns) of an n-long block-cyclic dimension on process `proc` of `procs`.
inline int local_count(uint32_t n, int nb, int proc, int procs) {
  const int nn = int(n), zero = 0;
  return numroc_(&nn, &nb, &proc, &zero, &procs);
}
// Block-cyclic index maps (first block at process 0): the process of global index i, its local
// index there, and back.
inline int owner(uint32_t i, int nb, int procs) { return int((i / uint32_t(nb)) % uint32_t(procs)); }
inline uint32_t to_local(uint32_t i, int nb, int procs) { return (i / uint32_t(nb * procs)) * uint32_t(nb) + i % uint32_t(nb); }
inline uint32_t to_global(uint32_t l, int nb, int proc, int procs) {
  return ((l / uint32_t(nb)) * uint32_t(procs) + uint32_t(proc)) * uint32_t(nb) + l % uint32_t(nb);
}

}  // namespace radiosity::dist
