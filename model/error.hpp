#pragma once
// Errors in three tiers (STYLE.md): our own bugs are asserts; bad input at the edge is an
// InputError naming the file, line or element and what was expected; numerical outcomes are a
// status in a solver's result, never a throw.
#include <stdexcept>
#include <string>

namespace cohort {

/// Bad input: a file, a line (0 when unknown) or an element, and what was wrong with it.
class InputError : public std::runtime_error {
 public:
  InputError(std::string file, int line, std::string message)
      : std::runtime_error(compose(file, line, message)),
        file_(std::move(file)),
        line_(line),
        message_(std::move(message)) {}

  const std::string& file() const { return file_; }
  int line() const { return line_; }
  /// The message without the "file:line: " prefix.
  const std::string& detail() const { return message_; }

 private:
  static std::string compose(const std::string& file, int line, const std::string& message) {
    std::string out = file.empty() ? std::string("<input>") : file;
    if (line > 0) {
      out.push_back(':');
      out.append(std::to_string(line));
    }
    out.append(": ");
    out.append(message);
    return out;
  }
  std::string file_;
  int line_;
  std::string message_;
};

}  // namespace cohort
