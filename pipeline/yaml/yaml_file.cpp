// open_yaml: see yaml/include/pipeline/yaml_file.hpp.
#include "pipeline/yaml_file.hpp"

#include <cerrno>
#include <filesystem>

namespace pipeline {

rt::Result<std::shared_ptr<cv::FileStorage>> open_yaml(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return rt::make_error(path + ": no such " + what, ENOENT);
  auto fs = std::make_shared<cv::FileStorage>();
  try {
    if (!fs->open(path, cv::FileStorage::READ | cv::FileStorage::FORMAT_YAML))
      return rt::make_error(path + ": cannot be read as YAML");
  } catch (const cv::Exception& e) {
    return rt::make_error(path + ": not valid YAML: " + e.msg);
  }
  return fs;
}

}  // namespace pipeline
