// The tracking loop's correlation and template resampling (pipeline/ncc.hpp)
// against OpenCV's: the same scores and sizes, and no allocation once warm.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>

#include <utility>

#include "alloc_counter.hpp"
#include "pipeline/ncc.hpp"

TEST_CASE("ncc: best_ncc finds cv::matchTemplate's best match, in exact sums, allocating nothing once sized") {
  cv::RNG rng(20261218);
  pipeline::NccScratch scratch;
  for (const auto& [window, side] : {std::pair{cv::Size(117, 117), 21}, std::pair{cv::Size(60, 41), 9},
                                     std::pair{cv::Size(191, 150), 95}, std::pair{cv::Size(30, 30), 25}}) {
    cv::Mat image(window, CV_8UC1);
    rng.fill(image, cv::RNG::UNIFORM, 0, 256);
    cv::GaussianBlur(image, image, cv::Size(5, 5), 0.0);  // texture at a patch's scale
    // The template: a patch of the image, brightened and with noise, as a
    // taught template seen again.
    const cv::Point truth(rng.uniform(0, window.width - side + 1), rng.uniform(0, window.height - side + 1));
    cv::Mat templ = image(cv::Rect(truth, cv::Size(side, side))).clone();
    cv::Mat noise(templ.size(), CV_8UC1);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 12);
    templ = templ * 0.8 + noise + 20;
    cv::Mat scores;
    cv::matchTemplate(image, templ, scores, cv::TM_CCOEFF_NORMED);
    double expected = 0.0;
    cv::Point expected_at;
    cv::minMaxLoc(scores, nullptr, &expected, nullptr, &expected_at);
    double best = 0.0;
    cv::Point at;
    pipeline::best_ncc(image, templ, scratch, best, at);
    CAPTURE(window);
    CAPTURE(side);
    CHECK(at == expected_at);
    CHECK(at == truth);
    CHECK(best == doctest::Approx(expected).epsilon(1e-4));
    // Elsewhere too: the score at every position is matchTemplate's.
    for (int k = 0; k < 20; ++k) {
      const cv::Point p(rng.uniform(0, scores.cols), rng.uniform(0, scores.rows));
      double one = 0.0;
      cv::Point one_at;
      pipeline::best_ncc(image(cv::Rect(p, templ.size())), templ, scratch, one, one_at);
      CHECK(one == doctest::Approx(scores.at<float>(p)).epsilon(1e-3).scale(1.0));
    }
    // The scores it leaves behind are every position's, as the repeater's
    // sub-pixel peak reads them.
    pipeline::best_ncc(image, templ, scratch, best, at);
    REQUIRE(scratch.cols == scores.cols);
    REQUIRE(scratch.rows == scores.rows);
    for (int k = 0; k < 50; ++k) {
      const cv::Point p(rng.uniform(0, scores.cols), rng.uniform(0, scores.rows));
      CHECK(scratch.score(p.x, p.y) == doctest::Approx(scores.at<float>(p)).epsilon(1e-3).scale(1.0));
    }
    if (!testutil::alloc_counting_available()) continue;
    testutil::CountAllocations count;
    pipeline::best_ncc(image, templ, scratch, best, at);
    CHECK(count.count() == 0);
    // Reserved for the window, as the Repeater reserves for the image, the
    // first search allocates nothing either.
    pipeline::NccScratch fresh;
    fresh.reserve(window.width, window.height);
    testutil::CountAllocations first;
    pipeline::best_ncc(image, templ, fresh, best, at);
    CHECK(first.count() == 0);
    CHECK(at == truth);
  }
  // A flat template matches nothing; one larger than the window does not fit.
  double best = 0.0;
  cv::Point at;
  pipeline::best_ncc(cv::Mat(40, 40, CV_8UC1, cv::Scalar(7)), cv::Mat(9, 9, CV_8UC1, cv::Scalar(90)), scratch, best, at);
  CHECK(best == -1.0);
  pipeline::best_ncc(cv::Mat(8, 40, CV_8UC1, cv::Scalar(7)), cv::Mat(9, 9, CV_8UC1, cv::Scalar(90)), scratch, best, at);
  CHECK(best == -1.0);
  // A template whose products would overflow the sums is refused, not scored.
  cv::Mat wide(pipeline::kMaxNccTemplateSide + 1, pipeline::kMaxNccTemplateSide + 1, CV_8UC1);
  rng.fill(wide, cv::RNG::UNIFORM, 0, 256);
  cv::Mat around(wide.rows + 4, wide.cols + 4, CV_8UC1, cv::Scalar(0));
  wide.copyTo(around(cv::Rect(2, 2, wide.cols, wide.rows)));
  pipeline::best_ncc(around, wide, scratch, best, at);
  CHECK(best == -1.0);
  pipeline::best_ncc(around, wide(cv::Rect(0, 0, pipeline::kMaxNccTemplateSide, pipeline::kMaxNccTemplateSide)), scratch,
                     best, at);
  CHECK(best == doctest::Approx(1.0).epsilon(1e-6));
  CHECK(at == cv::Point(2, 2));
}

TEST_CASE("ncc: resample_area shrinks as cv::resize's INTER_AREA does, at whole and fractional ratios") {
  cv::RNG rng(20261219);
  cv::Mat src(21, 21, CV_8UC1);
  rng.fill(src, cv::RNG::UNIFORM, 0, 256);
  cv::Mat buffer(21, 21, CV_8UC1);
  for (const int n : {21, 19, 15, 11, 7}) {
    cv::Mat expected;
    cv::resize(src, expected, cv::Size(n, n), 0, 0, cv::INTER_AREA);
    cv::Mat out = buffer(cv::Rect(0, 0, n, n));
    const uchar* before = out.data;
    pipeline::resample_area(src, out);
    CAPTURE(n);
    CHECK(out.data == before);  // into the caller's buffer
    double worst = 0.0;
    cv::minMaxLoc(cv::abs(cv::Mat_<int>(out) - cv::Mat_<int>(expected)), nullptr, &worst);
    CHECK(worst <= 1.0);  // rounding only
  }
  // A flat source stays flat, to the level.
  cv::Mat flat(21, 21, CV_8UC1, cv::Scalar(77)), out(8, 8, CV_8UC1);
  pipeline::resample_area(flat, out);
  CHECK(cv::countNonZero(out != 77) == 0);
}

TEST_CASE("ncc: resample grows as cv::resize's INTER_LINEAR does") {
  cv::RNG rng(20261220);
  cv::Mat src(21, 21, CV_8UC1);
  rng.fill(src, cv::RNG::UNIFORM, 0, 256);
  for (const int n : {23, 31, 45, 63}) {
    cv::Mat expected, out(n, n, CV_8UC1);
    cv::resize(src, expected, cv::Size(n, n), 0, 0, cv::INTER_LINEAR);
    pipeline::resample(src, out);
    CAPTURE(n);
    double worst = 0.0;
    cv::minMaxLoc(cv::abs(cv::Mat_<int>(out) - cv::Mat_<int>(expected)), nullptr, &worst);
    CHECK(worst <= 1.0);
  }
}
