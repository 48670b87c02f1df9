#pragma once
// The exception for errors the user can fix: config keys, flags, volume files, rank/block counts.
// The message names the source (file:line:column, a flag, a file path), the bad value and what is
// accepted. cli/main.cpp maps it to exit code 2; everything else exits 1.

#include <stdexcept>
#include <string>

namespace tessera {

class InputError : public std::runtime_error {
  public:
    explicit InputError(const std::string& message) : std::runtime_error(message) {}
};

}  // namespace tessera
