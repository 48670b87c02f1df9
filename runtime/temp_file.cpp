#include "runtime/temp_file.h"

#include "runtime/interrupt.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <stdexcept>
#include <system_error>

#include <fmt/format.h>

namespace tessera::runtime {

TempFile::TempFile(const std::string& final_path, const std::string& extension, Naming naming)
    : final_path_(final_path) {
    // O_TMPFILE needs /proc at commit (linkat through /proc/self/fd): without it, or when
    // TESSERA_NAMED_TEMP_FILES is set (the tests of the signal handlers' removal), Named.
    const char* force_named = std::getenv("TESSERA_NAMED_TEMP_FILES");
    if (naming == Naming::Unnamed && !(force_named && *force_named) &&
        ::access("/proc/self/fd", X_OK) == 0) {
        const auto slash = final_path.rfind('/');
        const std::string dir = slash == std::string::npos ? "." : final_path.substr(0, slash + 1);
        fd_ = ::open(dir.c_str(), O_TMPFILE | O_WRONLY | O_CLOEXEC, 0666);
        if (fd_ >= 0) {
            unnamed_ = true;
            path_ = final_path + " (unnamed temporary file)";
            return;
        }
        // No O_TMPFILE here (EOPNOTSUPP, EISDIR on old kernels, ...): a named file, which also
        // reports a missing directory by its name.
    }
    make_named(extension, false);
}

void TempFile::make_named(const std::string& extension, bool link) {
    std::string stem = final_path_;
    if (!extension.empty() && stem.size() >= extension.size() &&
        stem.compare(stem.size() - extension.size(), extension.size(), extension) == 0) {
        stem.resize(stem.size() - extension.size());
    }
    std::random_device device;
    const std::string proc_fd = fmt::format("/proc/self/fd/{}", fd_);
    for (int attempt = 0;; ++attempt) {
        const unsigned long long bits =
            (static_cast<unsigned long long>(device()) << 32) ^ device();
        std::string name = fmt::format("{}.tmp.{}.{:016x}{}", stem, ::getpid(), bits, extension);
        register_temp_file(name);  // before it exists: a signal now removes nothing or it
        int result;
        if (link) {
            // linkat never replaces an existing name (EEXIST), like O_EXCL. Through /proc, which
            // needs no privilege (AT_EMPTY_PATH would need CAP_DAC_READ_SEARCH).
            result = ::linkat(AT_FDCWD, proc_fd.c_str(), AT_FDCWD, name.c_str(), AT_SYMLINK_FOLLOW);
        } else {
            fd_ = ::open(name.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0666);
            result = fd_ >= 0 ? 0 : -1;
        }
        const int error = errno;
        temp_file_created(name);
        if (result == 0) {
            path_ = std::move(name);
            unnamed_ = false;
            return;
        }
        unregister_temp_file(name);
        if (error != EEXIST || attempt >= 16) {
            throw std::system_error(error, std::generic_category(),
                                    fmt::format("cannot {} {}", link ? "link" : "create", name));
        }
    }
}

TempFile::~TempFile() {
    if (fd_ >= 0) ::close(fd_);  // an unnamed file goes with its last descriptor
    if (unnamed_) return;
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
    if (unnamed_) {
        throw std::logic_error(
            fmt::format("{}: closing an unnamed temporary file before commit() loses it", path_));
    }
    const int result = ::close(fd_);
    const int error = errno;
    fd_ = -1;
    if (result != 0) {
        throw std::system_error(error, std::generic_category(), fmt::format("closing {}", path_));
    }
}

void TempFile::commit() {
    if (unnamed_) {
        // Straight to the final name where it is free (then no temporary name ever exists, and
        // no signal can leave one); else under a temporary name, renamed over the final file.
        const std::string proc_fd = fmt::format("/proc/self/fd/{}", fd_);
        if (::linkat(AT_FDCWD, proc_fd.c_str(), AT_FDCWD, final_path_.c_str(), AT_SYMLINK_FOLLOW) ==
            0) {
            unnamed_ = false;
            path_ = final_path_;
            committed_ = true;
            try {
                close();
            } catch (const std::system_error&) {
                ::unlink(final_path_.c_str());  // its data may be incomplete
                throw;
            }
            return;
        }
        if (errno != EEXIST) {
            const int error = errno;
            throw std::system_error(error, std::generic_category(),
                                    fmt::format("linking {} as {}", path_, final_path_));
        }
        make_named("", true);
    }
    close();
    if (std::rename(path_.c_str(), final_path_.c_str()) != 0) {
        const int error = errno;  // before the message's allocation can change it
        throw std::system_error(error, std::generic_category(),
                                fmt::format("renaming {} to {}", path_, final_path_));
    }
    committed_ = true;
}

}  // namespace tessera::runtime
