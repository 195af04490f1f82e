// Eigenvalues of a dense real matrix of any size, for the assembly path's branch
// check (the spectrum of the coupling Jacobian at every accepted path point).
// Eigen's EigenSolver spends a tenth of a cold solve there on 6 x 6
// matrices; this is the textbook route without its generality: Householder
// reduction to upper Hessenberg form, then Francis double-shift QR steps on
// the unreduced window only (eigenvalues, no Schur vectors), in plain loops
// over a caller-owned buffer (no allocation; the reflectors are built in
// place, so there is no size limit).
#pragma once

namespace ccr {

/// Eigenvalues of the n x n matrix in `a` (column-major, leading dimension
/// n; overwritten) into re[0..n) and im[0..n). A real eigenvalue has im
/// exactly 0 (so does each of a 2 x 2 block's two real ones); a complex
/// pair is stored as (re, +im), (re, -im). Returns false if the QR
/// iteration did not converge within 30 n double-shift steps (the outputs
/// are then unspecified).
bool hessenbergQrEigenvalues(double* a, int n, double* re, double* im);

}  // namespace ccr
