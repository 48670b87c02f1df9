#pragma once
// Temporary files for outputs that must never be seen half-written: a file is written under an
// unpredictable temporary name next to its final one and renamed over it when complete. The name
// is registered for removal on SIGINT and SIGTERM (runtime/interrupt.h) before the file exists,
// so no signal can leave it behind, and it is created exclusively, so an existing file or a
// planted symbolic link of that name is never opened or truncated by the creation. Write through
// fd() (write_all) to keep that for the whole write; a writer that must reopen the file by its
// name (an image library) has only the name's unpredictability.

#include <cstddef>
#include <string>

namespace tessera::runtime {

class TempFile {
  public:
    // Creates "<final_path without extension>.tmp.<pid>.<16 random hex digits><extension>"
    // (`extension` is kept last for writers that pick the format by it, e.g. ".png"; "" for
    // none) with O_CREAT | O_EXCL | O_NOFOLLOW, mode 0666 less the umask, retrying another name
    // on a clash. Throws std::system_error naming the path if it cannot be created.
    explicit TempFile(const std::string& final_path, const std::string& extension = "");
    // Closes the descriptor; removes the file unless commit() renamed it.
    ~TempFile();
    TempFile(const TempFile&) = delete;
    TempFile& operator=(const TempFile&) = delete;

    const std::string& path() const { return path_; }
    // The open descriptor (write-only), or -1 after close().
    int fd() const { return fd_; }
    // Writes all of `text` at the current offset. Throws std::system_error naming the path.
    void write_all(const void* data, std::size_t size);
    // Closes the descriptor (writers that reopen the file by its name call it first). Throws
    // std::system_error naming the path if close() reports an error (deferred write errors).
    void close();
    // Closes the descriptor and renames the file to the final path. Throws std::system_error
    // naming both paths on failure (the temporary file is then removed by the destructor).
    void commit();

  private:
    std::string final_path_;
    std::string path_;
    int fd_ = -1;
    bool committed_ = false;
};

}  // namespace tessera::runtime
