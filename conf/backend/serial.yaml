# One replica in this process: the reference that every other backend matches bit for bit.
name: serial
workers: 1
