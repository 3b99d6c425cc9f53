// Outcomes at I/O and configuration boundaries: a value or an error message
// (with errno where one exists), never an exception across an RT thread.
#pragma once

#include <string>
#include <utility>
#include <variant>

namespace rt {

struct Error {
  std::string message;
  int code = 0;  // errno when the error came from the OS, else 0
};

template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::move(value)) {}
  Result(Error error) : v_(std::move(error)) {}

  bool ok() const { return v_.index() == 0; }
  explicit operator bool() const { return ok(); }
  T& value() { return std::get<0>(v_); }
  const T& value() const { return std::get<0>(v_); }
  T& operator*() { return value(); }
  T* operator->() { return &value(); }
  const Error& error() const { return std::get<1>(v_); }

 private:
  std::variant<T, Error> v_;
};

struct Ok {};
using Status = Result<Ok>;

inline Error make_error(std::string message, int code = 0) { return Error{std::move(message), code}; }

}  // namespace rt
