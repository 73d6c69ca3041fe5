// Pinocchio's full step on the cases of benches/tick.rs, timed the same way
// (median of batches): forward kinematics and the task frames' Jacobians
// (LOCAL_WORLD_ALIGNED; by computeJointJacobians + getFrameJacobian, or by
// computeFrameJacobian per frame, whichever is faster on the case), the task
// rows stacked, and the damped normal system of the smaller side solved by
// Eigen's LLT. Reads the case files that benches/tick.rs writes
// (target/bench-cases/NAME.case), checks that its q̇ is dpik's, and prints
// "NAME NANOSECONDS" per case.
//
// A case file: `urdf PATH`, then `task LINK KIND` per task (pose, position,
// orientation) with `theta ...` (its θ̄, angular first) on the next line,
// `joint NAME Q MU` per joint (dpik's order), `qdot ...` (dpik's answer).

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <Eigen/Cholesky>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace pin = pinocchio;

struct TaskCase {
  std::string link, kind;
  std::vector<double> theta;  // angular first, as dpik
};

struct Case {
  std::string name, urdf;
  std::vector<TaskCase> tasks;
  std::vector<std::string> joints;
  std::vector<double> q, mu, qdot;
};

static bool read_case(const std::filesystem::path& path, Case& c) {
  std::ifstream in(path);
  std::string line;
  c.name = path.stem().string();
  while (std::getline(in, line)) {
    std::istringstream s(line);
    std::string key;
    s >> key;
    if (key == "urdf") {
      std::getline(s >> std::ws, c.urdf);
    } else if (key == "task") {
      TaskCase t;
      s >> t.link >> t.kind;
      c.tasks.push_back(t);
    } else if (key == "theta" && !c.tasks.empty()) {
      double x;
      while (s >> x) c.tasks.back().theta.push_back(x);
    } else if (key == "joint") {
      std::string name;
      double q, mu;
      s >> name >> q >> mu;
      c.joints.push_back(name);
      c.q.push_back(q);
      c.mu.push_back(mu);
    } else if (key == "qdot") {
      double x;
      while (s >> x) c.qdot.push_back(x);
    }
  }
  return !c.urdf.empty() && !c.tasks.empty() && c.qdot.size() == c.joints.size();
}

// The rows a task takes from a LOCAL_WORLD_ALIGNED frame Jacobian (Pinocchio's
// rows are linear first: 0-2 v, 3-5 ω), in dpik's order (ω first).
static std::vector<int> rows_of(const std::string& kind) {
  if (kind == "pose") return {3, 4, 5, 0, 1, 2};
  if (kind == "position") return {0, 1, 2};
  return {3, 4, 5};
}

struct Step {
  const pin::Model& model;
  pin::Data data;
  std::vector<pin::FrameIndex> frames;
  std::vector<std::vector<int>> rows;
  Eigen::VectorXd theta, mu;
  Eigen::MatrixXd J, frame_jacobian, normal, scaled;
  Eigen::VectorXd qdot, rhs, y;
  Eigen::LLT<Eigen::MatrixXd> llt;
  int m;

  Step(const pin::Model& model, const Case& c, const std::vector<int>& index)
      : model(model), data(model) {
    m = 0;
    std::vector<double> theta_all;
    for (const auto& t : c.tasks) {
      frames.push_back(model.getFrameId(t.link));
      rows.push_back(rows_of(t.kind));
      m += static_cast<int>(rows.back().size());
      theta_all.insert(theta_all.end(), t.theta.begin(), t.theta.end());
    }
    theta = Eigen::Map<Eigen::VectorXd>(theta_all.data(), m);
    mu.resize(model.nv);
    for (int j = 0; j < model.nv; ++j) mu[j] = c.mu[index[j]];
    J.setZero(m, model.nv);
    frame_jacobian.setZero(6, model.nv);
    normal.setZero(std::min(m, model.nv), std::min(m, model.nv));
    scaled.setZero(m, model.nv);
    qdot.setZero(model.nv);
    rhs.setZero(model.nv);
    y.setZero(m);
  }

  // `per_frame`: each frame's Jacobian by computeFrameJacobian (kinematics
  // along that frame's support only); else computeJointJacobians once (all
  // joints) and getFrameJacobian per frame. Which is faster depends on the
  // robot and its tasks; the bench times both.
  const Eigen::VectorXd& operator()(const Eigen::VectorXd& q, bool per_frame) {
    if (!per_frame) pin::computeJointJacobians(model, data, q);
    int at = 0;
    for (size_t t = 0; t < frames.size(); ++t) {
      frame_jacobian.setZero();
      if (per_frame)
        pin::computeFrameJacobian(model, data, q, frames[t], pin::LOCAL_WORLD_ALIGNED, frame_jacobian);
      else
        pin::getFrameJacobian(model, data, frames[t], pin::LOCAL_WORLD_ALIGNED, frame_jacobian);
      for (int r : rows[t]) J.row(at++) = frame_jacobian.row(r);
    }
    if (m < model.nv) {
      // (J M⁻¹ Jᵀ + I) y = θ̄, q̇ = M⁻¹ Jᵀ y.
      scaled.noalias() = J * mu.cwiseInverse().asDiagonal();
      normal.noalias() = scaled * J.transpose();
      normal.diagonal().array() += 1.0;
      llt.compute(normal);
      y = theta;
      llt.solveInPlace(y);
      qdot.noalias() = scaled.transpose() * y;
    } else {
      // (Jᵀ J + M) q̇ = Jᵀ θ̄.
      normal.noalias() = J.transpose() * J;
      normal.diagonal() += mu;
      rhs.noalias() = J.transpose() * theta;
      llt.compute(normal);
      llt.solveInPlace(rhs);
      qdot = rhs;
    }
    return qdot;
  }
};

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: pinocchio_step CASE_DIR [SECONDS]\n";
    return 2;
  }
  const double seconds = argc > 2 ? std::stod(argv[2]) : 2.0;
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(argv[1]))
    if (e.path().extension() == ".case") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  int status = 0;
  for (const auto& f : files) {
    Case c;
    if (!read_case(f, c)) {
      std::cerr << f << ": not a case file\n";
      status = 1;
      continue;
    }
    pin::Model model;
    pin::urdf::buildModel(c.urdf, model);
    if (model.nq != model.nv || model.nv != static_cast<int>(c.joints.size())) {
      std::cerr << c.name << ": skipped (Pinocchio has nq " << model.nq << ", nv " << model.nv
                << "; dpik " << c.joints.size() << " joints)\n";
      continue;
    }
    // Pinocchio's joint j (1-based) is dpik's joint index[j - 1].
    std::vector<int> index;
    for (pin::JointIndex j = 1; j < static_cast<pin::JointIndex>(model.njoints); ++j) {
      auto it = std::find(c.joints.begin(), c.joints.end(), model.names[j]);
      index.push_back(static_cast<int>(it - c.joints.begin()));
    }
    Eigen::VectorXd q(model.nq), want(model.nv);
    for (int j = 0; j < model.nv; ++j) {
      q[j] = c.q[index[j]];
      want[j] = c.qdot[index[j]];
    }
    Step step(model, c, index);
    bool same = true;
    for (bool per_frame : {false, true}) {
      const Eigen::VectorXd& got = step(q, per_frame);
      const double error = (got - want).norm() / std::max(want.norm(), 1e-300);
      if (!(error < 1e-6)) {
        std::cerr << c.name << ": Pinocchio's q̇ differs from dpik's by " << error
                  << " (relative): not the same problem\n";
        same = false;
      }
    }
    if (!same) {
      status = 1;
      continue;
    }
    // Each route in batches of about 1 ms, the two in turn; per route the
    // median batch over `seconds`; the faster route's is printed.
    using clock = std::chrono::steady_clock;
    long per_batch = 1;
    for (;;) {
      auto t0 = clock::now();
      for (long i = 0; i < per_batch; ++i) step(q, false);
      if (clock::now() - t0 > std::chrono::microseconds(1000) || per_batch > (1L << 30)) break;
      per_batch *= 2;
    }
    std::vector<double> ns[2];
    const auto end = clock::now() + std::chrono::duration<double>(seconds);
    while (clock::now() < end || ns[1].size() < 11) {
      for (int route = 0; route < 2; ++route) {
        auto t0 = clock::now();
        for (long i = 0; i < per_batch; ++i) step(q, route == 1);
        ns[route].push_back(std::chrono::duration<double, std::nano>(clock::now() - t0).count() /
                            per_batch);
      }
    }
    double best = 0;
    for (auto& v : ns) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      const double median = v[v.size() / 2];
      best = best == 0 ? median : std::min(best, median);
    }
    std::printf("%s %.1f\n", c.name.c_str(), best);
    std::fflush(stdout);
  }
  return status;
}
