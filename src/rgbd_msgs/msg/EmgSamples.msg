# A block of raw EMG samples from all channels of an EMG system.

# header.stamp is the time of the block's first sample.
std_msgs/Header header

# Sampling rate of every channel (Hz), e.g. 2160 for a Delsys Trigno.
float64 sample_rate_hz

# Channel names, e.g. "deltoid_anterior" (length n_channels).
string[] channel_names

# Number of samples per channel in this block (n_samples).
uint32 samples_per_channel

# Raw EMG in volts, channel-major: samples[c * n_samples + i] is sample i of
# channel c (length n_channels * n_samples).
float64[] samples
