// A small sparse online GP (Csato & Opper 2002) in Eigen: the C++ reference that
// bench_live.py builds and times beside ladjax. Written for the benchmark from the
// published recursions (textbook alpha, C, Q form), not from any other implementation.
//
// Model: recursive ARD kernel over windows of tau rows of d features,
//   kappa_0 = 1, kappa_j = exp(-1/2 sum_k ((u_jk - u'_jk) / l_k)^2) * exp((kappa_{j-1} - 1) / rho),
//   k(s, s') = sf2 * kappa_tau;
// Gaussian likelihood; a sample is added when gamma > eps * k(x, x); over capacity the BV with
// the lowest |alpha_i|^2 / (Q_ii + C_ii) is deleted.
//
// Usage: live_reference DATA N_STEPS CAPACITY TAU DIM REPEATS [LENGTHSCALE]
//   DATA: float64 little-endian, N_STEPS windows (tau x dim, row-major) then N_STEPS targets.
// Prints one line per repeat: microseconds per sample over the whole stream, then the final
// number of BVs and the last predictive mean (a checksum against ladjax).
#include <Eigen/Dense>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <vector>

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Params {
  Vec inv_ls;  // 1 / l_k
  double sf2, rho, noise, eps;
};

struct SOGP {
  int cap, tau, dim, m = 0;
  Params p;
  RowMat basis;  // (cap + 1) x (tau * dim), one window a row (contiguous)
  Vec alpha;  // cap + 1
  Mat C, Q;   // (cap + 1) x (cap + 1)
  Vec k, e, s;

  SOGP(int cap_, int tau_, int dim_, Params p_) : cap(cap_), tau(tau_), dim(dim_), p(p_) {
    int n = cap + 1;
    basis = RowMat::Zero(n, tau * dim);
    alpha = Vec::Zero(n);
    C = Mat::Zero(n, n);
    Q = Mat::Zero(n, n);
    k = Vec::Zero(n);
    e = Vec::Zero(n);
    s = Vec::Zero(n);
  }

  double kernel(const double* a, const double* b) const {
    double kappa = 1.0;
    for (int j = 0; j < tau; ++j) {
      double acc = 0.0;
      for (int c = 0; c < dim; ++c) {
        double z = (a[j * dim + c] - b[j * dim + c]) * p.inv_ls[c];
        acc += z * z;
      }
      kappa = std::exp(-0.5 * acc) * std::exp((kappa - 1.0) / p.rho);
    }
    return p.sf2 * kappa;
  }

  // One sample; returns the predictive mean before the update.
  double update(const double* x, double y) {
    for (int i = 0; i < m; ++i) k[i] = kernel(basis.row(i).data(), x);
    double kss = p.sf2;
    auto km = k.head(m);
    double mu = km.dot(alpha.head(m));
    Vec ck = C.topLeftCorner(m, m) * km;
    double s2 = std::max(kss + km.dot(ck), 1e-12);
    double q = (y - mu) / (s2 + p.noise), r = -1.0 / (s2 + p.noise);
    e.head(m).noalias() = Q.topLeftCorner(m, m) * km;
    double gamma = kss - km.dot(e.head(m));
    if (gamma > p.eps * kss || m == 0) {
      s.head(m) = ck;
      s[m] = 1.0;
      alpha[m] = 0.0;
      C.row(m).head(m + 1).setZero();
      C.col(m).head(m + 1).setZero();
      Q.row(m).head(m + 1).setZero();
      Q.col(m).head(m + 1).setZero();
      ++m;
      alpha.head(m) += q * s.head(m);
      C.topLeftCorner(m, m).noalias() += r * s.head(m) * s.head(m).transpose();
      e[m - 1] = -1.0;
      Q.topLeftCorner(m, m).noalias() += (1.0 / gamma) * e.head(m) * e.head(m).transpose();
      for (int c = 0; c < tau * dim; ++c) basis(m - 1, c) = x[c];
    } else {
      double eta = 1.0 / (1.0 + gamma * r);
      s.head(m) = ck + e.head(m);
      alpha.head(m) += eta * q * s.head(m);
      C.topLeftCorner(m, m).noalias() += eta * r * s.head(m) * s.head(m).transpose();
    }
    if (m > cap) remove(lowest());
    return mu;
  }

  int lowest() const {
    int best = 0;
    double best_score = INFINITY;
    for (int i = 0; i < m; ++i) {
      double score = alpha[i] * alpha[i] / (Q(i, i) + C(i, i));
      if (score < best_score) best_score = score, best = i;
    }
    return best;
  }

  void remove(int i) {
    int last = m - 1;
    if (i != last) {  // move BV i to the end (a symmetric permutation), then drop the end
      alpha.row(i).swap(alpha.row(last));
      basis.row(i).swap(basis.row(last));
      C.row(i).head(m).swap(C.row(last).head(m));
      C.col(i).head(m).swap(C.col(last).head(m));
      Q.row(i).head(m).swap(Q.row(last).head(m));
      Q.col(i).head(m).swap(Q.col(last).head(m));
    }
    int n = last;
    double qs = Q(last, last), cs = C(last, last), as = alpha[last];
    Vec qv = Q.col(last).head(n), cv = C.col(last).head(n);
    Vec qc = qv + cv;
    alpha.head(n) -= (as / (qs + cs)) * qc;
    C.topLeftCorner(n, n).noalias() += qv * qv.transpose() / qs - qc * qc.transpose() / (qs + cs);
    Q.topLeftCorner(n, n).noalias() -= qv * qv.transpose() / qs;
    m = n;
  }

  double predict(const double* x) {
    double mu = 0.0;
    for (int i = 0; i < m; ++i) mu += kernel(basis.row(i).data(), x) * alpha[i];
    return mu;
  }
};

int main(int argc, char** argv) {
  if (argc != 7 && argc != 8) {
    std::fprintf(stderr, "usage: %s DATA N_STEPS CAPACITY TAU DIM REPEATS [LENGTHSCALE]\n",
                 argv[0]);
    return 2;
  }
  const char* path = argv[1];
  int n = std::atoi(argv[2]), cap = std::atoi(argv[3]), tau = std::atoi(argv[4]);
  int dim = std::atoi(argv[5]), repeats = std::atoi(argv[6]);
  std::vector<double> buf(static_cast<size_t>(n) * (tau * dim + 1));
  std::ifstream f(path, std::ios::binary);
  f.read(reinterpret_cast<char*>(buf.data()), buf.size() * sizeof(double));
  if (!f) {
    std::fprintf(stderr, "cannot read %s\n", path);
    return 2;
  }
  const double* xs = buf.data();
  const double* ys = buf.data() + static_cast<size_t>(n) * tau * dim;
  double ls = argc == 8 ? std::atof(argv[7]) : 1.0;
  Params p{Vec::Constant(dim, 1.0 / ls), 0.05, 1.01, 0.01, 1e-3};  // 1 / l, sf2, rho, sn2, eps
  for (int rep = 0; rep < repeats; ++rep) {
    SOGP gp(cap, tau, dim, p);
    auto t0 = std::chrono::steady_clock::now();
    double mu = 0.0;
    for (int t = 0; t < n; ++t) mu = gp.update(xs + static_cast<size_t>(t) * tau * dim, ys[t]);
    auto t1 = std::chrono::steady_clock::now();
    double us = std::chrono::duration<double, std::micro>(t1 - t0).count() / n;
    std::printf("%.4f %d %.12g\n", us, gp.m, mu + 0.0 * gp.predict(xs));
  }
  return 0;
}
