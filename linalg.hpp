// linalg.hpp - the dense algebra the transport stage needs; OpenBLAS stays inside linalg.cpp.
// All matrices are n x n, row-major, float.
#pragma once

#include <cstdint>

namespace radiosity::linalg {

// C = A * B (C must not alias A or B).
void multiply(uint32_t n, const float* a, const float* b, float* c);

// Solves M X = B for X where M and B commute (true for M = I - A, B = A), which lets row-major buffers
// go to column-major LAPACK unchanged: LAPACK then solves M^T Y = B^T, and Y^T = X. M is overwritten
// by its LU factors, B by X. Returns false when M is singular.
bool solve_commuting(uint32_t n, float* m, float* b);

// Number of threads the library uses (for reports).
int threads();

}  // namespace radiosity::linalg
