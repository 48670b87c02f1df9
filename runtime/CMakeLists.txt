# tessera_runtime: tasks, dependencies, priorities, cancellation, work-stealing deques, the
# scheduler and its trace. Depends on nothing of ours: the runtime knows nothing of rendering
# (docs/runtime.md), and the link lines of render/ and composite/ encode the layering.
add_library(tessera_runtime STATIC
  check.cpp
  interrupt.cpp
  log.cpp
  scheduler.cpp
  task.cpp
  temp_file.cpp
  thread_name.cpp
)
target_include_directories(tessera_runtime PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
                                                  $<INSTALL_INTERFACE:include/tessera>)
target_link_libraries(tessera_runtime
  PUBLIC spdlog::spdlog Threads::Threads
  PRIVATE tessera_warnings
)
