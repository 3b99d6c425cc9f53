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

// Where the tracked patch is: the image of its acquisition centre, and the
// similarity warp's scale and rotation (radians).
struct VispPose {
  cv::Point2f centre;
  float scale = 1.0f;
  float angle = 0.0f;
};

// vpTemplateTrackerSSDInverseCompositional with a similarity warp
// (vpTemplateTrackerWarpSRT) on a square patch, with its own pyramid.
class VispSsdTracker {
 public:
  VispSsdTracker(int patch, int levels);
  ~VispSsdTracker();
  void init(VispFrame& frame, cv::Point2f centre);
  // Through ViSP's API on the whole frame, as a user calls it. False when
  // ViSP reports divergence or throws.
  bool track(VispFrame& frame, VispPose& pose);
  // The same tracker fed only a side x side crop of `grey` around its last
  // position: ViSP 3.5 copies, pyramids and blurs the whole image it is given
  // on every call, so this is its cost without that image-wide work.
  bool track_crop(const cv::Mat& grey, int side, VispPose& pose);

 private:
  struct Impl;
  bool pose(VispPose& pose) const;
  std::unique_ptr<Impl> impl_;
  int patch_;
};

}  // namespace navbench
