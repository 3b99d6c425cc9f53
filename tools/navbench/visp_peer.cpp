// The ViSP peer: see visp_peer.hpp. Built as C++17.
#include "visp_peer.hpp"

#include <gsl/gsl_errno.h>
#include <visp3/core/vpImage.h>
#include <visp3/tt/vpTemplateTrackerSSDInverseCompositional.h>
#include <visp3/tt/vpTemplateTrackerWarpSRT.h>

#include <algorithm>

namespace navbench {

struct VispFrame::Impl {
  vpImage<unsigned char> image;
};

VispFrame::VispFrame() : impl_(new Impl) {}
VispFrame::~VispFrame() = default;

void VispFrame::set(const cv::Mat& m) {
  vpImage<unsigned char>& I = impl_->image;
  I.resize(static_cast<unsigned>(m.rows), static_cast<unsigned>(m.cols));
  for (int y = 0; y < m.rows; ++y) std::copy(m.ptr<uchar>(y), m.ptr<uchar>(y) + m.cols, I[static_cast<unsigned>(y)]);
}

struct VispSsdTracker::Impl {
  vpTemplateTrackerWarpSRT warp;
  vpTemplateTrackerSSDInverseCompositional tracker{&warp};
  cv::Point2f origin;
};

VispSsdTracker::VispSsdTracker(int patch) : impl_(new Impl), patch_(patch) {
  // ViSP solves with GSL, whose default handler aborts the process on a
  // singular matrix; with it off the failure surfaces as a ViSP exception or
  // a divergence, which counts as a lost patch.
  gsl_set_error_handler_off();
  // As ours: every pixel, three pyramid levels down to full resolution, at
  // most 20 iterations per level. (ViSP's tutorial settings, sampling 2 and
  // stopping at level 1, are faster and far less accurate here.)
  impl_->tracker.setSampling(1, 1);
  impl_->tracker.setLambda(0.001);
  impl_->tracker.setIterationMax(20);
  impl_->tracker.setPyramidal(3, 0);
}

VispSsdTracker::~VispSsdTracker() = default;

void VispSsdTracker::init(VispFrame& frame, cv::Point2f p) {
  const double h = patch_ / 2.0;
  // The square patch as two triangles; ViSP points are (row, column).
  const vpImagePoint tl(p.y - h, p.x - h), tr(p.y - h, p.x + h), br(p.y + h, p.x + h), bl(p.y + h, p.x - h);
  impl_->tracker.initFromPoints(frame.impl().image, {tl, tr, br, tl, br, bl}, false);
  impl_->origin = p;
}

bool VispSsdTracker::track(VispFrame& frame, cv::Point2f& centre) {
  try {
    impl_->tracker.track(frame.impl().image);
    if (impl_->tracker.getDiverge()) return false;
    // The warp maps reference-image points (u, v) = (column, row) to the
    // current image.
    vpColVector X1(2), X2(2);
    X1[0] = impl_->origin.x;
    X1[1] = impl_->origin.y;
    impl_->warp.warpX(X1, X2, impl_->tracker.getp());
    centre = cv::Point2f(static_cast<float>(X2[0]), static_cast<float>(X2[1]));
  } catch (const vpException&) {
    return false;
  }
  return true;
}

}  // namespace navbench
