// ViSP's SSD inverse-compositional template tracker behind a plain
// interface. ViSP 3.5's headers do not compile as C++20, so visp_peer.cpp is
// built as C++17 on its own and nothing of ViSP crosses this header.
#pragma once

#include <opencv2/core.hpp>

#include <memory>

namespace navbench {

// A frame converted to ViSP's image type once, shared by every tracker.
class VispFrame {
 public:
  VispFrame();
  ~VispFrame();
  void set(const cv::Mat& grey);
  struct Impl;
  Impl& impl() { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

// vpTemplateTrackerSSDInverseCompositional with a similarity warp
// (vpTemplateTrackerWarpSRT) on a square patch, with its own pyramid.
class VispSsdTracker {
 public:
  explicit VispSsdTracker(int patch);
  ~VispSsdTracker();
  void init(VispFrame& frame, cv::Point2f centre);
  // False when ViSP reports divergence or throws.
  bool track(VispFrame& frame, cv::Point2f& centre);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int patch_;
};

}  // namespace navbench
