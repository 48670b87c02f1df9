#include "runtime/temp_file.h"

#include "runtime/interrupt.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <random>
#include <system_error>

#include <fmt/format.h>

namespace tessera::runtime {

TempFile::TempFile(const std::string& final_path, const std::string& extension)
    : final_path_(final_path) {
    std::string stem = final_path;
    if (!extension.empty() && stem.size() >= extension.size() &&
        stem.compare(stem.size() - extension.size(), extension.size(), extension) == 0) {
        stem.resize(stem.size() - extension.size());
    }
    std::random_device device;
    for (int attempt = 0;; ++attempt) {
        const unsigned long long bits =
            (static_cast<unsigned long long>(device()) << 32) ^ device();
        path_ = fmt::format("{}.tmp.{}.{:016x}{}", stem, ::getpid(), bits, extension);
        register_temp_file(path_);  // before it exists: a signal now removes nothing or it
        fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0666);
        if (fd_ >= 0) return;
        const int error = errno;
        unregister_temp_file(path_);
        if (error != EEXIST || attempt >= 16) {
            throw std::system_error(error, std::generic_category(),
                                    fmt::format("cannot create {}", path_));
        }
    }
}

TempFile::~TempFile() {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_) ::unlink(path_.c_str());
    unregister_temp_file(path_);
}

void TempFile::write_all(const void* data, std::size_t size) {
    const char* at = static_cast<const char*>(data);
    while (size > 0) {
        const ssize_t n = ::write(fd_, at, size);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            const int error = n < 0 ? errno : EIO;
            throw std::system_error(error, std::generic_category(),
                                    fmt::format("writing {}", path_));
        }
        at += n;
        size -= static_cast<std::size_t>(n);
    }
}

void TempFile::close() {
    if (fd_ < 0) return;
    const int result = ::close(fd_);
    const int error = errno;
    fd_ = -1;
    if (result != 0) {
        throw std::system_error(error, std::generic_category(), fmt::format("closing {}", path_));
    }
}

void TempFile::commit() {
    close();
    if (std::rename(path_.c_str(), final_path_.c_str()) != 0) {
        const int error = errno;  // before the message's allocation can change it
        throw std::system_error(error, std::generic_category(),
                                fmt::format("renaming {} to {}", path_, final_path_));
    }
    committed_ = true;
}

}  // namespace tessera::runtime
