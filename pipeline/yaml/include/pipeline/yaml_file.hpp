// Opening a YAML file through cv::FileStorage with errors that name the file:
// missing, unreadable, or not YAML (OpenCV's parser message, with its line).
// Shared by navd's configuration and nomad-sim's world and camera files.
#pragma once

#include <opencv2/core.hpp>

#include <memory>
#include <string>

#include "rt/result.hpp"

namespace pipeline {

// `what` names the kind of file in the "no such ..." message.
rt::Result<std::shared_ptr<cv::FileStorage>> open_yaml(const std::string& path, const std::string& what);

}  // namespace pipeline
