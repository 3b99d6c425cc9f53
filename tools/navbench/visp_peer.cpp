// The ViSP peer: see visp_peer.hpp. Built as C++17.
#include "visp_peer.hpp"

#include <gsl/gsl_errno.h>
#include <visp3/core/vpImage.h>
#include <visp3/tt/vpTemplateTrackerSSDInverseCompositional.h>
#include <visp3/tt/vpTemplateTrackerWarpSRT.h>

#include <algorithm>
#include <cmath>

namespace navbench {

struct VispFrame::Impl {
  vpImage<unsigned char> image;
};

VispFrame::VispFrame() : impl_(new Impl) {}
VispFrame::~VispFrame() = default;

namespace {

void copy_into(const cv::Mat& m, vpImage<unsigned char>& I) {
  if (I.getRows() != static_cast<unsigned>(m.rows) || I.getCols() != static_cast<unsigned>(m.cols))
    I.resize(static_cast<unsigned>(m.rows), static_cast<unsigned>(m.cols));
  for (int y = 0; y < m.rows; ++y) std::copy(m.ptr<uchar>(y), m.ptr<uchar>(y) + m.cols, I[static_cast<unsigned>(y)]);
}

}  // namespace

void VispFrame::set(const cv::Mat& m) { copy_into(m, impl_->image); }

struct VispSsdTracker::Impl {
  vpTemplateTrackerWarpSRT warp;
  vpTemplateTrackerSSDInverseCompositional tracker{&warp};
  cv::Point2f origin, last;
  vpImage<unsigned char> crop;
};

VispSsdTracker::VispSsdTracker(int patch, int levels) : impl_(new Impl), patch_(patch) {
  // ViSP solves with GSL, whose default handler aborts the process on a
  // singular matrix; with it off the failure surfaces as a ViSP exception or
  // a divergence, which counts as a lost patch.
  gsl_set_error_handler_off();
  // As ours: every pixel, pyramid levels down to full resolution, at most 20
  // iterations per level. (ViSP's tutorial settings, sampling 2 and stopping
  // at level 1, are faster and far less accurate here.)
  impl_->tracker.setSampling(1, 1);
  impl_->tracker.setLambda(0.001);
  impl_->tracker.setIterationMax(20);
  impl_->tracker.setPyramidal(static_cast<unsigned>(levels), 0);
}

VispSsdTracker::~VispSsdTracker() = default;

void VispSsdTracker::init(VispFrame& frame, cv::Point2f p) {
  const double h = patch_ / 2.0;
  // The square patch as two triangles; ViSP points are (row, column).
  const vpImagePoint tl(p.y - h, p.x - h), tr(p.y - h, p.x + h), br(p.y + h, p.x + h), bl(p.y + h, p.x - h);
  impl_->tracker.initFromPoints(frame.impl().image, {tl, tr, br, tl, br, bl}, false);
  impl_->origin = impl_->last = p;
}

// The warp maps reference-image points (u, v) = (column, row) to the current
// image; the scale and rotation are read off the image of a unit step.
bool VispSsdTracker::pose(VispPose& out) const {
  const vpColVector p = impl_->tracker.getp();
  vpColVector X1(2), X2(2), X3(2);
  X1[0] = impl_->origin.x;
  X1[1] = impl_->origin.y;
  impl_->warp.warpX(X1, X2, p);
  X1[0] += 1.0;
  impl_->warp.warpX(X1, X3, p);
  out.centre = cv::Point2f(static_cast<float>(X2[0]), static_cast<float>(X2[1]));
  out.scale = static_cast<float>(std::hypot(X3[0] - X2[0], X3[1] - X2[1]));
  out.angle = static_cast<float>(std::atan2(X3[1] - X2[1], X3[0] - X2[0]));
  impl_->last = out.centre;
  return std::isfinite(out.centre.x) && std::isfinite(out.centre.y);
}

bool VispSsdTracker::track(VispFrame& frame, VispPose& out) {
  try {
    impl_->tracker.track(frame.impl().image);
    if (impl_->tracker.getDiverge()) return false;
    return pose(out);
  } catch (const vpException&) {
    return false;
  }
}

bool VispSsdTracker::track_crop(const cv::Mat& grey, int side, VispPose& out) {
  const int w = std::min(side, grey.cols), h = std::min(side, grey.rows);
  const int x0 = std::clamp(static_cast<int>(std::lround(impl_->last.x)) - w / 2, 0, grey.cols - w);
  const int y0 = std::clamp(static_cast<int>(std::lround(impl_->last.y)) - h / 2, 0, grey.rows - h);
  copy_into(grey(cv::Rect(x0, y0, w, h)), impl_->crop);
  // The SRT warp's translation is (p[2], p[3]): in crop coordinates it is
  // shifted by the crop's corner, and shifted back after.
  vpColVector p = impl_->tracker.getp();
  p[2] -= x0;
  p[3] -= y0;
  impl_->tracker.setp(p);
  bool diverged = false;
  try {
    impl_->tracker.track(impl_->crop);
    diverged = impl_->tracker.getDiverge();
  } catch (const vpException&) {
    diverged = true;
  }
  p = impl_->tracker.getp();
  p[2] += x0;
  p[3] += y0;
  impl_->tracker.setp(p);  // (clears ViSP's divergence flag: read above)
  return !diverged && pose(out);
}

}  // namespace navbench
