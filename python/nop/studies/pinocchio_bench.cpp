// Pinocchio C++'s rnea, aba and crba timed on one URDF: the live reference of `nop bench`
// (python/nop/studies/pinocchio_ref.py compiles and runs it).
//
// usage: pinocchio_bench URDF SAMPLES INNER
//
// The state is the one nop._core.time_dynamics uses (q_i = 0.1 i - 0.2, v_i = 0.3 - 0.05 i,
// a_i = tau_i = 0.5 i), and so is the timing: INNER calls of warm-up, then SAMPLES timings,
// each the mean over INNER calls (steady_clock, nanoseconds). Prints one JSON object on
// stdout: the per-call seconds of every variant, and the results at that state (tau, ddq, M)
// so that a test can check that the timed code computes what nop computes.
//
// Variants: Pinocchio's ABA and CRBA take a Convention (LOCAL or WORLD); both are timed and
// the caller takes the faster. Pinocchio's CRBA fills the upper triangle of M only, nop's
// fills all of M: the crba variants include the copy to the lower triangle, so both sides
// end with the whole matrix (crba_upper_* time Pinocchio's call alone, for the record).
//
// One file, compiled once per part (-DNOP_PART_RNEA, _ABA, _CRBA, none for main) so that the
// parts compile in parallel: each algorithm's instantiation over Pinocchio's joint variant is
// minutes of compiler time. The algorithm parts instantiate Pinocchio's templates here, with
// this build's flags; main (URDF loading, Data, printing) is compiled with
// PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION and uses the wheel's compiled parser.

#include <string>

#include "pinocchio/multibody.hpp"

namespace nop_bench {
using pinocchio::Convention;
using Vector = Eigen::VectorXd;
// Each returns one entry of the result, which the caller sums to keep the calls observable.
double rnea(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, const Vector& v, const Vector& a);
double aba(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, const Vector& v, const Vector& tau, Convention c);
double crba_upper(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, Convention c);
// CRBA with the strictly lower triangle copied from the upper one: the whole M, as nop's.
double crba_full(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, Convention c);
}  // namespace nop_bench

#if defined(NOP_PART_RNEA)
#include "pinocchio/algorithm/rnea.hpp"
double nop_bench::rnea(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, const Vector& v, const Vector& a) {
  return pinocchio::rnea(model, data, q, v, a)[0];
}
#elif defined(NOP_PART_ABA)
#include "pinocchio/algorithm/aba.hpp"
double nop_bench::aba(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, const Vector& v, const Vector& tau, Convention c) {
  return pinocchio::aba(model, data, q, v, tau, c)[0];
}
#elif defined(NOP_PART_CRBA)
#include "pinocchio/algorithm/crba.hpp"
double nop_bench::crba_upper(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, Convention c) {
  return pinocchio::crba(model, data, q, c)(0, model.nv - 1);
}
double nop_bench::crba_full(const pinocchio::Model& model, pinocchio::Data& data, const Vector& q, Convention c) {
  pinocchio::crba(model, data, q, c);
  data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  return data.M(model.nv - 1, 0);
}
#else
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "pinocchio/parsers/urdf.hpp"

namespace {

using Clock = std::chrono::steady_clock;

// Per-call seconds of `call`: INNER calls of warm-up, then SAMPLES means over INNER calls.
// The sum of one entry of each result keeps the calls observable to the optimiser.
template <typename Call>
std::vector<double> time_calls(Call call, long samples, long inner, double& sink) {
  for (long i = 0; i < inner; ++i) sink += call();
  std::vector<double> out;
  out.reserve(static_cast<std::size_t>(samples));
  for (long s = 0; s < samples; ++s) {
    const auto start = Clock::now();
    for (long i = 0; i < inner; ++i) sink += call();
    const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - start).count();
    out.push_back(static_cast<double>(ns) * 1e-9 / static_cast<double>(inner));
  }
  return out;
}

void print_array(const char* key, const double* x, long n, bool last = false) {
  std::printf("\"%s\": [", key);
  for (long i = 0; i < n; ++i) std::printf("%s%.17g", i ? ", " : "", x[i]);
  std::printf("]%s\n", last ? "" : ",");
}

int fail(const std::string& why) {
  std::fprintf(stderr, "pinocchio_bench: %s\n", why.c_str());
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) return fail("usage: pinocchio_bench URDF SAMPLES INNER");
  const std::string urdf = argv[1];
  const long samples = std::atol(argv[2]);
  const long inner = std::atol(argv[3]);
  if (samples < 1 || inner < 1) return fail("SAMPLES and INNER must be positive integers");

  pinocchio::Model model;
  try {
    pinocchio::urdf::buildModel(urdf, model);
  } catch (const std::exception& e) {
    return fail("cannot load " + urdf + ": " + e.what());
  }
  // nop's state vectors have one coordinate per joint; a joint with nq != nv (continuous:
  // cos, sin) would need a conversion this bench does not make.
  if (model.nq != model.nv)
    return fail("nq = " + std::to_string(model.nq) + " != nv = " + std::to_string(model.nv) +
                " (continuous or multi-DoF joints): the state cannot be nop's");
  pinocchio::Data data(model);
  const long n = model.nv;
  Eigen::VectorXd q(n), v(n), a(n);
  for (long i = 0; i < n; ++i) {
    // Each product rounded before the sum, as Rust computes it: -march=native would fuse
    // them (FMA) and move the state by an ulp from nop's.
    volatile double dq = 0.1 * static_cast<double>(i), dv = 0.05 * static_cast<double>(i);
    q[i] = dq - 0.2;
    v[i] = 0.3 - dv;
    a[i] = 0.5 * static_cast<double>(i);
  }
  const Eigen::VectorXd& tau = a;  // nop times aba with tau = a

  using pinocchio::Convention;
  double sink = 0.0;
  auto rnea = [&] { return nop_bench::rnea(model, data, q, v, a); };
  auto aba = [&](Convention c) { return [&, c] { return nop_bench::aba(model, data, q, v, tau, c); }; };
  auto crba_upper = [&](Convention c) { return [&, c] { return nop_bench::crba_upper(model, data, q, c); }; };
  auto crba_full = [&](Convention c) { return [&, c] { return nop_bench::crba_full(model, data, q, c); }; };
  struct Row {
    const char* name;
    std::vector<double> seconds;
  };
  std::vector<Row> rows;
  rows.push_back({"rnea", time_calls(rnea, samples, inner, sink)});
  rows.push_back({"aba_local", time_calls(aba(Convention::LOCAL), samples, inner, sink)});
  rows.push_back({"aba_world", time_calls(aba(Convention::WORLD), samples, inner, sink)});
  rows.push_back({"crba_local", time_calls(crba_full(Convention::LOCAL), samples, inner, sink)});
  rows.push_back({"crba_world", time_calls(crba_full(Convention::WORLD), samples, inner, sink)});
  rows.push_back({"crba_upper_local", time_calls(crba_upper(Convention::LOCAL), samples, inner, sink)});
  rows.push_back({"crba_upper_world", time_calls(crba_upper(Convention::WORLD), samples, inner, sink)});

  // The results at the timed state, each from a fresh call of a timed function (LOCAL convention).
  nop_bench::rnea(model, data, q, v, a);
  const Eigen::VectorXd tau_out = data.tau;
  nop_bench::aba(model, data, q, v, tau, Convention::LOCAL);
  const Eigen::VectorXd ddq_out = data.ddq;
  nop_bench::crba_full(model, data, q, Convention::LOCAL);
  // Row-major, as nop returns M.
  std::vector<double> mass(static_cast<std::size_t>(n * n));
  for (long i = 0; i < n; ++i)
    for (long j = 0; j < n; ++j) mass[static_cast<std::size_t>(i * n + j)] = data.M(i, j);

  std::printf("{\n\"pinocchio_version\": \"%s\",\n", PINOCCHIO_VERSION);
  std::printf("\"eigen_version\": \"%d.%d.%d\",\n", EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION, EIGEN_MINOR_VERSION);
  std::printf("\"nv\": %ld,\n\"samples\": %ld,\n\"inner\": %ld,\n", n, samples, inner);
  std::printf("\"joints\": [");
  for (int j = 1; j < model.njoints; ++j) std::printf("%s\"%s\"", j > 1 ? ", " : "", model.names[static_cast<std::size_t>(j)].c_str());
  std::printf("],\n\"seconds\": {\n");
  for (std::size_t r = 0; r < rows.size(); ++r) {
    print_array(rows[r].name, rows[r].seconds.data(), static_cast<long>(rows[r].seconds.size()), r + 1 == rows.size());
  }
  std::printf("},\n");
  print_array("q", q.data(), n);
  print_array("v", v.data(), n);
  print_array("a", a.data(), n);
  print_array("rnea_tau", tau_out.data(), n);
  print_array("aba_ddq", ddq_out.data(), n);
  print_array("crba_mass_row_major", mass.data(), n * n);
  std::printf("\"sink\": %.17g\n}\n", sink);
  return 0;
}
#endif
