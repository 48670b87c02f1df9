#pragma once
// Timing helpers for the micro-benchmarks: the median of several runs of a callable.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <thread>
#include <vector>

namespace tessera::bench {

template <typename F>
double median_seconds(int repeats, F&& f) {
    std::vector<double> times;
    for (int i = 0; i < repeats; ++i) {
        auto start = std::chrono::steady_clock::now();
        f();
        times.push_back(
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    }
    std::sort(times.begin(), times.end());
    return times[times.size() / 2];
}

inline void print_header(const char* name) {
    std::printf("# %s, commit %s, %u hardware threads, 1 thread used\n", name, TESSERA_COMMIT,
                std::thread::hardware_concurrency());
}

}  // namespace tessera::bench
