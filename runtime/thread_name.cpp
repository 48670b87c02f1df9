#include "runtime/thread_name.h"

#include <pthread.h>

namespace tessera::runtime {

void name_this_thread(const std::string& name) {
    constexpr std::size_t kMax = 15;  // Linux's TASK_COMM_LEN less the terminating zero
    (void)pthread_setname_np(pthread_self(), name.substr(0, kMax).c_str());
}

}  // namespace tessera::runtime
